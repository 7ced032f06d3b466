"""The ensemble's answer as a band, rebuilt from the member folders alone.

:func:`aggregate` reads every ``DIR/*/member.json`` with its ``summary.json`` (or
``failure.json``), ``series.csv`` and ``profile.csv`` and writes ``DIR/ensemble.json`` and one
figure per storm, ``DIR/STORM_band.png``. Per storm, over the completed members (status ok or
degraded; diverged, failed, errored and lost members are listed with their message and left
out of the statistics):

- ``outcomes``: n, min, p10, median, p90, max and mean of each member's maximum scour depth,
  ridge, hole width and position (``summary['scour']``), and of every number found under
  ``summary['loads']`` or ``summary['piping']`` (wall load, exit-gradient / piping maxima) when
  the case writes them; ``bottom_reached`` counts the members whose hole reached the bottom of
  the sand layer (their depth then means "at least");
- ``max_depth_over_time``: the same quantiles of the maximum scour depth (``series.csv``) at the
  output times of the window (multiples of ``output_interval`` and the end; each member's row
  recorded at the first step that reached that time, its last row at the end, which is the
  depth of its summary);
- ``final_profile``: the envelope (min, p10, median, p90, max) of the bed level ``zb`` and of the
  scour depth at the end (``profile.csv``), on the x of the finest member (a member with another
  spacing is interpolated);
- ``sensitivity``: the Spearman rank correlation of every perturbation with every outcome, and
  the most influential perturbation (largest ``|rho|``) per outcome.

Quantiles are numpy's default (linear interpolation between order statistics); p10/p90 of a
handful of members are therefore close to min/max. No Dask here.
"""

import csv
import glob
import math
import os

import numpy as np

from isph_twin.ensemble.member import COMPLETED
from isph_twin.ensemble.member import MEMBER_FILE
from isph_twin.ensemble.member import outcome
from isph_twin.ensemble.member import read_member
from isph_twin.ensemble.member import read_summary
from isph_twin.ensemble.member import write_json

ENSEMBLE_FILE = 'ensemble.json'
SCOUR_KEYS = ('max_depth', 'max_ridge', 'width_at_half_depth', 'x_at_max')
EXTRA_SECTIONS = ('loads', 'piping')      # numbers aggregated when a case writes them
QUANTILES = (('p10', 10.0), ('median', 50.0), ('p90', 90.0))


class AggregateError(ValueError):
    """A folder that holds no ensemble members."""


def stats(values):
    """n, min, p10, median, p90, max and mean of the finite ``values`` (None for each when
    there are none)."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    doc = {'n': int(v.size)}
    if v.size == 0:
        doc.update({k: None for k in ('min', 'p10', 'median', 'p90', 'max', 'mean')})
        return doc
    doc['min'] = float(v.min())
    for name, q in QUANTILES:
        doc[name] = float(np.percentile(v, q))
    doc['max'] = float(v.max())
    doc['mean'] = float(v.mean())
    return doc


def _band(rows):
    """Quantiles along axis 0 of a (members, points) array."""
    a = np.asarray(rows, dtype=float)
    doc = {'min': a.min(axis=0).tolist()}
    for name, q in QUANTILES:
        doc[name] = np.percentile(a, q, axis=0).tolist()
    doc['max'] = a.max(axis=0).tolist()
    return doc


def _numbers(tree, prefix):
    """Dotted names and values of the finite numbers (not bools) in a nested dict."""
    out = {}
    if not isinstance(tree, dict):
        return out
    for k, v in tree.items():
        name = f'{prefix}.{k}'
        if isinstance(v, dict):
            out.update(_numbers(v, name))
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out[name] = float(v)
    return out


def member_outcomes(summary):
    """The scalar outcomes of one member's summary: ``scour.*`` (SCOUR_KEYS) and every number
    under ``loads`` / ``piping``."""
    sc = summary.get('scour') or {}
    out = {f'scour.{k}': (float(sc[k]) if isinstance(sc.get(k), (int, float)) else None)
           for k in SCOUR_KEYS}
    for section in EXTRA_SECTIONS:
        out.update(_numbers(summary.get(section), section))
    return out


def _read_columns(path, names):
    """Float columns ``names`` of a CSV file, or None when it is missing or lacks them."""
    try:
        with open(path, newline='', encoding='utf-8') as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return None
    if not rows or any(n not in rows[0] for n in names):
        return None
    return {n: np.array([float(r[n]) for r in rows]) for n in names}


def spearman(x, y):
    """Spearman's rank correlation of two sequences (average ranks for ties); None when
    either is constant or there are fewer than 3 pairs."""
    from scipy.stats import rankdata
    pairs = [(a, b) for a, b in zip(x, y) if a is not None and b is not None
             and math.isfinite(a) and math.isfinite(b)]
    if len(pairs) < 3:
        return None
    rx = rankdata([p[0] for p in pairs])
    ry = rankdata([p[1] for p in pairs])
    if np.ptp(rx) == 0.0 or np.ptp(ry) == 0.0:
        return None
    return float(np.corrcoef(rx, ry)[0, 1])


def _time_band(dirs):
    """Quantiles of the maximum scour depth at the output times of the window: t_k = k times
    the (largest) output interval of the members and the window's end; a member's value at t_k
    is its row recorded at the first step that reached t_k (as the runner records it), its
    last row at the end."""
    cols, interval, end = [], 0.0, None
    for d in dirs:
        c = _read_columns(os.path.join(d, 'series.csv'), ('t', 'max_depth'))
        s = read_summary(d)
        if c is None or not c['t'].size or s is None:
            continue
        cols.append(c)
        interval = max(interval, float(s['config']['output_interval']))
        end = float(s['duration']) if end is None else min(end, float(s['duration']))
    if not cols:
        return None
    tol = 1e-9 * max(1.0, end)
    t = np.arange(0.0, end + tol, interval)
    if end - t[-1] > tol:
        t = np.append(t, end)
    rows = []
    for c in cols:
        k = np.minimum(np.searchsorted(c['t'], t - tol), c['t'].size - 1)
        k[-1] = c['t'].size - 1
        rows.append(c['max_depth'][k])
    doc = {'t': t.tolist(), 'members': len(cols)}
    doc.update(_band(rows))
    return doc


def _profile_band(dirs):
    cols = [c for c in (_read_columns(os.path.join(d, 'profile.csv'),
                                      ('x', 'zb0', 'zb', 'scour_depth')) for d in dirs)
            if c is not None and c['x'].size]
    if not cols:
        return None
    ref = max(cols, key=lambda c: c['x'].size)
    x = ref['x']
    zb = [np.interp(x, c['x'], c['zb']) for c in cols]
    depth = [np.interp(x, c['x'], c['scour_depth']) for c in cols]
    return {'x': x.tolist(), 'zb0': ref['zb0'].tolist(), 'members': len(cols),
            'zb': _band(zb), 'scour_depth': _band(depth)}


def _storm(name, entries, perturbations):
    done = [e for e in entries if e['status'] in COMPLETED]
    names = sorted({k for e in done for k in e['outcomes']})
    outcomes = {k: stats([e['outcomes'].get(k) for e in done]) for k in names}
    bottom = sum(1 for e in done if e['bottom_reached'])
    sens = {}
    most = {}
    for k in names:
        ys = [e['outcomes'].get(k) for e in done]
        rows = []
        for p in perturbations:
            rho = spearman([e['perturbation'].get(p) for e in done], ys)
            rows.append({'perturbation': p, 'spearman': rho})
        rows.sort(key=lambda r: -abs(r['spearman']) if r['spearman'] is not None else 1.0)
        sens[k] = rows
        most[k] = rows[0]['perturbation'] if rows and rows[0]['spearman'] is not None else None
    dirs = [e['dir'] for e in done]
    return {
        'members': len(entries),
        'completed': len(done),
        'not_completed': {e['name']: {'status': e['status'], 'message': e['message']}
                          for e in entries if e['status'] not in COMPLETED},
        'outcomes': outcomes,
        'bottom_reached': bottom,
        'max_depth_over_time': _time_band(dirs),
        'final_profile': _profile_band(dirs),
        'sensitivity': sens,
        'most_influential': most,
    }


def collect(out_dir):
    """One entry per member folder of ``out_dir`` (sorted by name): plan, status, message and
    outcomes."""
    entries = []
    for path in sorted(glob.glob(os.path.join(out_dir, '*', MEMBER_FILE))):
        d = os.path.dirname(path)
        m = read_member(d)
        if m is None:
            continue
        status, message = outcome(d)
        s = read_summary(d) if status != 'missing' else None
        entries.append({
            'name': m['name'], 'storm': m['storm'], 'dir': d, 'status': status,
            'message': message, 'bag': m['bag'], 'bag_start': m['bag_start'],
            'duration': m['duration'], 'perturbation': m['perturbation'],
            'outcomes': member_outcomes(s) if s is not None else {},
            'bottom_reached': bool((s or {}).get('scour', {}).get('bottom_reached')),
            'wall_time_s': (s or {}).get('wall_time_s'),
        })
    return entries


def aggregate(out_dir, plots=True):
    """Rebuild ``ensemble.json`` (and the figures) of the ensemble in ``out_dir`` from its
    member folders; returns the document. AggregateError when there is no member folder."""
    entries = collect(out_dir)
    if not entries:
        raise AggregateError(f'{out_dir} holds no ensemble member (no */{MEMBER_FILE})')
    perturbations = []
    for e in entries:
        perturbations += [p for p in e['perturbation'] if p not in perturbations]
    counts = {}
    for e in entries:
        counts[e['status']] = counts.get(e['status'], 0) + 1
    storms = {}
    for e in entries:
        storms.setdefault(e['storm'], []).append(e)
    doc = {
        'dir': os.path.abspath(out_dir),
        'members': len(entries),
        'counts': counts,
        'completed': sum(1 for e in entries if e['status'] in COMPLETED),
        'perturbations': perturbations,
        'quantiles': 'numpy.percentile, linear interpolation',
        'storms': {name: _storm(name, es, perturbations) for name, es in storms.items()},
        'member_list': [{k: e[k] for k in ('name', 'storm', 'status', 'message', 'bag_start',
                                           'perturbation', 'wall_time_s')}
                        | {'max_depth': e['outcomes'].get('scour.max_depth'),
                           'bottom_reached': e['bottom_reached']}
                        for e in entries],
    }
    write_json(os.path.join(out_dir, ENSEMBLE_FILE), doc)
    if plots:
        for name, st in doc['storms'].items():
            plot_storm(os.path.join(out_dir, f'{name}_band.png'), name, st)
    return doc


def plot_storm(path, name, st):
    """Three panels: the maximum scour depth over time (median, p10-p90, min-max), the bed
    envelope at the end, and the rank correlations of the perturbations with the maximum
    scour depth."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(9.0, 10.0), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(3, 1, 1)
    tb = st['max_depth_over_time']
    if tb is not None:
        t = tb['t']
        ax.fill_between(t, tb['min'], tb['max'], color='C0', alpha=0.15, label='min-max')
        ax.fill_between(t, tb['p10'], tb['p90'], color='C0', alpha=0.35, label='p10-p90')
        ax.plot(t, tb['median'], 'C0-', label='median')
    ax.set_xlabel('t [s] (model time of the window)')
    ax.set_ylabel('max scour depth [m]')
    ax.set_title(f'{name}: {st["completed"]} of {st["members"]} members completed'
                 + (f', {st["bottom_reached"]} reached the bottom of the sand'
                    if st['bottom_reached'] else ''))
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper left', fontsize='small')
    ax = fig.add_subplot(3, 1, 2)
    pb = st['final_profile']
    if pb is not None:
        x = pb['x']
        ax.step(x, pb['zb0'], where='mid', color='k', ls='--', lw=1, label='initial bed')
        ax.fill_between(x, pb['zb']['min'], pb['zb']['max'], step='mid', color='C3',
                        alpha=0.15, label='min-max')
        ax.fill_between(x, pb['zb']['p10'], pb['zb']['p90'], step='mid', color='C3',
                        alpha=0.35, label='p10-p90')
        ax.step(x, pb['zb']['median'], where='mid', color='C3', label='median')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('bed level at the end [m]')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='lower right', fontsize='small')
    ax = fig.add_subplot(3, 1, 3)
    rows = [r for r in st['sensitivity'].get('scour.max_depth', [])
            if r['spearman'] is not None]
    if rows:
        ax.barh([r['perturbation'] for r in rows], [r['spearman'] for r in rows], color='C2')
        ax.invert_yaxis()
    ax.set_xlim(-1.0, 1.0)
    ax.axvline(0.0, color='k', lw=0.8)
    ax.set_xlabel('Spearman rank correlation with the max scour depth')
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
