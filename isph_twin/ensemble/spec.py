"""The ensemble spec: what to run (a case and configuration, one or more storms = bag windows)
and how to perturb it (a listed grid or a seeded Latin-hypercube sample), validated against the
parameter declarations of :mod:`isph_twin.params` like every config; and the plan of members
it gives.

A spec is a YAML mapping (the format is in the README, "Ensembles")::

    case: seawall_overflow
    config: seawall_overflow_twin.yaml   # optional; default: the shipped config/CASE.yaml
    set: {output_interval: 0.5}          # optional fixed overrides (declared parameters)
    storms:                              # one or more bag windows
      - {name: kamaishi, bag: ../bags/kamaishi_2011, start: 1465.0, duration: 30.0}
    grid:                                # every combination of the listed values ...
      bag_start_shift: [-0.02, 0.0, 0.02]
      forcing.factor: [0.7, 1.0, 1.5]
    # ... or a Latin-hypercube sample of `size` members in the given [lo, hi] ranges:
    # latin_hypercube: {size: 9, seed: 1, ranges: {forcing.factor: [0.7, 1.5]}}

Relative paths (``config``, ``bag``) are taken from the spec file's folder. A perturbation is
``bag_start_shift`` [s] (added to the storm's ``start``) or any declared parameter (``isph-twin
params``: ``forcing.factor``, ``sand.grain_diameter``, ``sand.porosity``,
``sand.grain_density``, ``solver.dx`` ...); every value is validated by its declaration, and a
``forcing.factor`` outside the uncertainty a storm's bag states in its provenance (e.g. "uncertain
by -30 %/+50 %" for Kamaishi) is refused. The same perturbations apply to every storm; member
``STORM-NNN`` is sample NNN of storm STORM.

No Dask here: the plan is plain data, which :mod:`isph_twin.ensemble.engine` hands to the
workers.
"""

import itertools
import math
import os
import re

import numpy as np
import yaml

from isph_twin import params

SHIFT = 'bag_start_shift'       # the one perturbation that is a run option, not a parameter
# parameters a spec may not set or perturb: each member's own window and output folder
RESERVED = ('case', 'duration', 'checkpoint.', 'record.', 'rerun.')
TOP_KEYS = ('case', 'config', 'set', 'storms', 'grid', 'latin_hypercube')
STORM_KEYS = ('name', 'bag', 'start', 'duration')
NAME_RE = re.compile(r'^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$')
# "uncertain by -30 %/+50 %" in the provenance of a bag (isph_twin.io.bags)
UNCERTAINTY_RE = re.compile(r'uncertain by\s*-\s*(\d+(?:\.\d+)?)\s*%\s*/\s*\+\s*(\d+(?:\.\d+)?)'
                            r'\s*%')


class SpecError(ValueError):
    """An ensemble spec that cannot be used; the message names the entry at fault."""


def _reserved(name):
    return any(name == r or (r.endswith('.') and name.startswith(r)) for r in RESERVED)


def _param(name, where):
    if name == SHIFT:
        return None
    if name not in params.PARAMS:
        raise SpecError(f'{where}: unknown parameter {name!r}; a perturbation is {SHIFT} [s] or '
                        'a declared parameter (see isph-twin params)')
    if _reserved(name):
        raise SpecError(f'{where}: {name} is set by the ensemble itself (the storm window and '
                        "each member's output folder)")
    return params.PARAMS[name]


def _value(name, value, where):
    """A perturbation value validated by its declaration (bag_start_shift: a finite number)."""
    p = _param(name, where)
    if p is None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
                float(value)):
            raise SpecError(f'{where}: {SHIFT} must be a finite number [s], got {value!r}')
        return float(value)
    try:
        return p.validate(value)
    except ValueError as e:
        raise SpecError(f'{where}: {e}') from None


def _path(base, value, where):
    if not isinstance(value, str) or not value:
        raise SpecError(f'{where}: expected a path, got {value!r}')
    path = value if os.path.isabs(value) else os.path.join(base, value)
    return os.path.normpath(os.path.abspath(path))


def bag_factor_range(bag):
    """(lo, hi) of the factors on the level that the bag's stated uncertainty allows (from
    "uncertain by -A %/+B %" in its provenance record), or None when it states none."""
    from isph_twin.io.bagio import read_forcing
    from isph_twin.io.sinks import BAG_RECORD
    prov = read_forcing(bag).metadata.get(BAG_RECORD, {})
    text = ' '.join(str(prov.get(k, '')) for k in ('uncertainty', 'transfer'))
    m = UNCERTAINTY_RE.search(text)
    if m is None:
        return None
    return 1.0 - float(m.group(1)) / 100.0, 1.0 + float(m.group(2)) / 100.0


def _storms(doc, base, where='storms'):
    storms = doc.get('storms')
    if not isinstance(storms, list) or not storms:
        raise SpecError(f'{where}: expected a list of one or more storms (name, bag, start, '
                        'duration)')
    out, names = [], set()
    for i, s in enumerate(storms):
        w = f'{where}[{i}]'
        if not isinstance(s, dict):
            raise SpecError(f'{w}: expected a mapping with {", ".join(STORM_KEYS)}')
        for k in s:
            if k not in STORM_KEYS:
                raise SpecError(f'{w}.{k}: unknown key; a storm has {", ".join(STORM_KEYS)}')
        for k in STORM_KEYS:
            if k not in s:
                raise SpecError(f'{w}: missing {k!r}')
        name = s['name']
        if not isinstance(name, str) or not NAME_RE.match(name):
            raise SpecError(f'{w}.name: {name!r} is not a usable folder name (letters, digits, '
                            '_ . -)')
        if name in names:
            raise SpecError(f'{w}.name: {name!r} is used twice')
        names.add(name)
        bag = _path(base, s['bag'], f'{w}.bag')
        if not os.path.exists(bag):
            raise SpecError(f'{w}.bag: {bag} does not exist')
        start = s['start']
        if isinstance(start, bool) or not isinstance(start, (int, float)) or not (
                math.isfinite(float(start)) and start >= 0.0):
            raise SpecError(f'{w}.start: expected a time >= 0 [s] after the first sample of the '
                            f'bag, got {start!r}')
        try:
            duration = params.PARAMS['duration'].validate(s['duration'])
        except ValueError as e:
            raise SpecError(f'{w}.duration: {e}') from None
        if duration <= 0.0:
            raise SpecError(f'{w}.duration: must be > 0 s')
        out.append({'name': name, 'bag': bag, 'start': float(start), 'duration': duration})
    return out


def _overrides(doc):
    raw = doc.get('set') or {}
    if not isinstance(raw, dict):
        raise SpecError('set: expected a mapping of parameter names to values')
    flat = params.flatten(raw)
    out = {}
    for name, value in flat.items():
        if name == SHIFT:
            raise SpecError(f'set.{name}: {SHIFT} is a perturbation (grid or latin_hypercube), '
                            'the storm start is storms[].start')
        out[name] = _value(name, value, f'set.{name}')
    return out


def _grid(doc):
    grid = doc['grid']
    if not isinstance(grid, dict) or not grid:
        raise SpecError('grid: expected a mapping of perturbations to lists of values')
    names, values = [], []
    for name, vals in grid.items():
        where = f'grid.{name}'
        _param(name, where)
        if not isinstance(vals, list) or not vals:
            raise SpecError(f'{where}: expected a list of one or more values')
        names.append(name)
        values.append([_value(name, v, f'{where}[{i}]') for i, v in enumerate(vals)])
    return names, [dict(zip(names, combo)) for combo in itertools.product(*values)]


def _latin_hypercube(doc):
    lhs = doc['latin_hypercube']
    if not isinstance(lhs, dict):
        raise SpecError('latin_hypercube: expected a mapping with size, seed, ranges')
    for k in lhs:
        if k not in ('size', 'seed', 'ranges'):
            raise SpecError(f'latin_hypercube.{k}: unknown key; expected size, seed, ranges')
    size, seed = lhs.get('size'), lhs.get('seed')
    if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= 100000:
        raise SpecError(f'latin_hypercube.size: expected a member count 1..100000, got {size!r}')
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SpecError(f'latin_hypercube.seed: expected an integer >= 0 (the sample must be '
                        f'reproducible), got {seed!r}')
    ranges = lhs.get('ranges')
    if not isinstance(ranges, dict) or not ranges:
        raise SpecError('latin_hypercube.ranges: expected a mapping of perturbations to [lo, hi]')
    names, lo, hi, kinds = [], [], [], []
    for name, r in ranges.items():
        where = f'latin_hypercube.ranges.{name}'
        p = _param(name, where)
        if p is not None and p.type not in (int, float):
            raise SpecError(f'{where}: {name} is not a number; list its values in a grid')
        if not isinstance(r, list) or len(r) != 2:
            raise SpecError(f'{where}: expected [lo, hi]')
        a, b = (_value(name, v, f'{where}[{i}]') for i, v in enumerate(r))
        if not a < b:
            raise SpecError(f'{where}: expected lo < hi, got [{a}, {b}]')
        names.append(name)
        lo.append(float(a))
        hi.append(float(b))
        kinds.append(int if p is not None and p.type is int else float)
    from scipy.stats import qmc
    unit = qmc.LatinHypercube(d=len(names), rng=np.random.default_rng(seed)).random(size)
    sample = qmc.scale(unit, lo, hi)
    members = []
    for row in sample:
        m = {}
        for name, kind, v in zip(names, kinds, row):
            m[name] = int(round(v)) if kind is int else float(v)
        members.append(m)
    return names, members


def _check_factors(storms, names, samples, where):
    """Refuse a forcing.factor outside the uncertainty a storm's bag states."""
    if 'forcing.factor' not in names:
        return
    values = [s['forcing.factor'] for s in samples]
    for st in storms:
        rng = bag_factor_range(st['bag'])
        if rng is None:
            continue
        bad = [v for v in values if not rng[0] - 1e-12 <= v <= rng[1] + 1e-12]
        if bad:
            raise SpecError(f'{where}.forcing.factor: {bad[0]:g} is outside the uncertainty that '
                            f'{st["bag"]} states for its level (factors {rng[0]:g} to '
                            f'{rng[1]:g}; storm {st["name"]!r})')


def load_spec(path):
    """Read and validate the ensemble spec at ``path``; returns the normalized spec (absolute
    paths, validated values, the sample listed in ``samples``). SpecError naming the bad
    entry; FileNotFoundError / OSError when it cannot be read."""
    with open(path, 'r', encoding='utf-8') as f:
        try:
            doc = yaml.safe_load(f)
        except yaml.YAMLError as e:
            raise SpecError(f'{path}: not valid YAML: {e}') from None
    try:
        return normalize(doc, os.path.dirname(os.path.abspath(path)))
    except SpecError as e:
        raise SpecError(f'{path}: {e}') from None


def normalize(doc, base):
    """The validated spec of the mapping ``doc`` (relative paths from folder ``base``)."""
    if not isinstance(doc, dict):
        raise SpecError('expected a mapping (case, storms, grid or latin_hypercube ...)')
    for k in doc:
        if k not in TOP_KEYS:
            raise SpecError(f'{k}: unknown key; a spec has {", ".join(TOP_KEYS)}')
    case = doc.get('case')
    try:
        case = params.PARAMS['case'].validate(case)
    except ValueError as e:
        raise SpecError(f'case: {e}') from None
    from isph_twin.offline.run_outputs import driving_kind
    if driving_kind({'case': case}) is None:
        raise SpecError(f'case: {case!r} takes no input; an ensemble of storms runs a scour case')
    config = doc.get('config')
    if config is not None:
        config = _path(base, config, 'config')
        try:
            params.load_config(config)
        except FileNotFoundError:
            raise SpecError(f'config: {config} does not exist') from None
        except (OSError, ValueError) as e:
            raise SpecError(f'config: {" ".join(str(e).split())}') from None
    else:
        config = params.default_config_path(case)
    overrides = _overrides(doc)
    storms = _storms(doc, base)
    if 'grid' in doc and 'latin_hypercube' in doc:
        raise SpecError('grid and latin_hypercube: give one sampling, not both')
    if 'grid' in doc:
        sampling, (names, samples) = 'grid', _grid(doc)
    elif 'latin_hypercube' in doc:
        sampling, (names, samples) = 'latin_hypercube', _latin_hypercube(doc)
    else:
        sampling, names, samples = 'none', [], [{}]
    _check_factors(storms, names, samples, sampling)
    if 'forcing.factor' in overrides and 'forcing.factor' not in names:
        _check_factors(storms, ['forcing.factor'], [overrides], 'set')
    if SHIFT in names:
        for st in storms:
            for s in samples:
                if st['start'] + s[SHIFT] < 0.0:
                    raise SpecError(f'{sampling}.{SHIFT}: {s[SHIFT]:g} s moves storm '
                                    f'{st["name"]!r} (start {st["start"]:g} s) before its '
                                    'first sample')
    return {'case': case, 'config': config, 'set': overrides, 'storms': storms,
            'sampling': sampling, 'perturbations': names, 'samples': samples,
            'source': {k: doc[k] for k in ('grid', 'latin_hypercube') if k in doc}}


def members(spec):
    """The members of a normalized spec, storm by storm: name, storm, bag, bag_start,
    duration, the sample's perturbation and the parameter values the member runs with."""
    out = []
    width = max(3, len(str(len(spec['samples']) - 1)))
    for st in spec['storms']:
        for k, sample in enumerate(spec['samples']):
            values = dict(spec['set'])
            values.update({n: v for n, v in sample.items() if n != SHIFT})
            out.append({
                'name': f'{st["name"]}-{k:0{width}d}',
                'storm': st['name'],
                'index': k,
                'case': spec['case'],
                'config': spec['config'],
                'bag': st['bag'],
                'bag_start': st['start'] + float(sample.get(SHIFT, 0.0)),
                'duration': st['duration'],
                'perturbation': dict(sample),
                'set': values,
            })
    return out
