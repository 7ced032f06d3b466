"""Run a named case offline: step it to a simulated duration, record a time series, and write
``summary.json``, ``series.csv``, ``config.yaml`` and PNG plots into an output folder.

No ROS, MCAP or Rerun here; :func:`run_case` is what ``isph-twin run`` calls. Recorders and
viewers plug in as *sinks* (:mod:`isph_twin.io.sinks` has the MCAP and Rerun ones); the
driving input of a scour case comes in as a *forcing* (e.g. read from a bag). The sink protocol
and the guard that calls the sinks (an output that fails never stops the run) are in
:mod:`isph_twin.io.sinks`.
"""

import csv
import datetime
import json
import logging
import math
import os
import re
import sys
import time

import numpy as np

from isph_twin import params
from isph_twin.io.sinks import GuardedSinks
from isph_twin.params import ConfigError

log = logging.getLogger(__name__)

MAX_WARNING_EXAMPLES = 5     # distinct warning messages kept (and printed) per run


class _Warnings:
    """Count warnings by kind (the message with its numbers blanked); keep the first few."""

    def __init__(self, echo):
        self.count = 0
        self.steps = 0
        self.kinds = {}
        self.first = []
        self._echo = echo

    def add(self, messages, step, t):
        if not messages:
            return
        self.steps += 1
        for msg in messages:
            self.count += 1
            kind = re.sub(r'[-+]?\d[\d.]*(e[-+]?\d+)?', '#', msg)
            if kind not in self.kinds:
                self.kinds[kind] = 0
                if len(self.first) < MAX_WARNING_EXAMPLES:
                    self.first.append({'step': int(step), 't': float(t), 'message': msg})
                    self._echo(f'warning (step {step}, t = {t:.4g} s): {msg}')
                    if len(self.first) == MAX_WARNING_EXAMPLES:
                        self._echo('further new kinds of warnings are counted, not printed')
            self.kinds[kind] += 1

    def summary(self):
        return {'count': self.count, 'steps_with_warnings': self.steps,
                'by_kind': dict(self.kinds), 'first': list(self.first)}


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    return v


def full_config(cfg):
    """Defaults overlaid with ``cfg`` (flat dict), validated; raises ConfigError."""
    values = params.defaults()
    try:
        values.update(params.validate(dict(cfg)))
    except ValueError as e:
        raise ConfigError(str(e)) from None
    return values


def run_case(cfg, out_dir=None, duration=None, progress=True, forcing=None, sinks=(),
             stop=None):
    """Build ``cfg['case']`` and step it until ``t >= duration`` (default ``cfg['duration']``).

    Records ``case.observe(model)`` with t, step, dt, PPE iterations/residual and wall-clock time
    every ``cfg['output_interval']`` of simulated time (and at the start and the end). Writes the
    outputs into ``out_dir`` when given. Returns the summary dict; its ``status`` is ``'ok'``
    (the run completed and the case's state checks held, :mod:`isph_twin.core.health`),
    ``'degraded'`` (it completed, but a check broke: the state stopped being water; ``message``
    and ``checks`` say which and when), ``'diverged'`` (``SimulationDiverged``; ``message``
    says why), ``'failed'`` (out of memory, usually particles that left the domain) or
    ``'interrupted'`` (Ctrl-C).
    Raises :class:`ConfigError` for a configuration that cannot be built.

    Scour cases (vertical_jet, seawall_overflow) step through their
    :class:`isph_twin.twin.twin.Twin` (inflow, outlet, bed) and, unless supervisor.enabled is
    false, through the node's :class:`isph_twin.twin.supervisor.Supervisor` (a fault is rolled
    back and retried; ERROR ends the run as diverged), and also write the bed profile;
    ``forcing`` (a :class:`isph_twin.twin.forcing.ForcingSeries`, e.g. read from a bag) then
    sets their driving input before every step. An input value the case refuses
    (``ValueError``) is a counted warning; the previous input stays.

    ``sinks``: recorders and viewers (see the module docstring); their reports go into
    ``summary['outputs']``. ``stop``: a callable polled before every step; a true return
    value (a reason, e.g. ``'SIGTERM'``) ends the run as ``'interrupted'``, with every output
    written and closed as after the last step.
    """
    cfg = full_config(cfg)
    if duration is not None:
        cfg = full_config({**cfg, 'duration': duration})
    duration = cfg['duration']
    interval = cfg['output_interval']
    started = datetime.datetime.now(datetime.timezone.utc)
    guarded = GuardedSinks(sinks, lambda msg: log.warning(msg))
    try:
        return _run(cfg, out_dir, duration, interval, started, progress, forcing, guarded,
                    stop)
    finally:
        guarded.close()


def _run(cfg, out_dir, duration, interval, started, progress, forcing, sinks, stop):

    if out_dir is not None:
        os.makedirs(out_dir, exist_ok=True)
        params.dump_config(cfg, os.path.join(out_dir, 'config.yaml'))

    from isph_twin import cases
    from isph_twin.core import sph
    from isph_twin.core.solver import SimulationDiverged

    from isph_twin.twin import supervisor as supervision
    from isph_twin.twin.twin import SCOUR_CASES
    from isph_twin.twin.twin import Twin

    t_build = time.perf_counter()
    tw = ck = resumed = sup = None
    try:
        if cfg['checkpoint.dir'] or cfg['checkpoint.resume']:
            tw, ck, resumed = _checkpointed_twin(cfg)
        elif cfg['case'] in SCOUR_CASES:
            tw = Twin(cfg)
        case = tw.case if tw is not None else cases.build(cfg['case'], cfg)
    except ValueError as e:
        raise ConfigError(f'cannot build case {cfg["case"]!r}: {e}') from None
    if tw is not None:
        # the scour cases step as in the node: through the Twin and, unless
        # supervisor.enabled is false, its supervisor (a fault is rolled back and retried)
        sup = supervision.from_config(tw, cfg)
        if ck is not None:
            ck.supervisor = sup
    model = case.model
    st = model.state
    n_fluid = int(np.count_nonzero(st.kind == sph.FLUID))
    water_count = {'initial': n_fluid, 'max': n_fluid}
    scour = hasattr(case, 'bed')
    if forcing is not None and not scour:
        raise ConfigError(f'case {cfg["case"]!r} takes no input; only the scour cases do')
    if forcing is not None and forcing.kind != case.forcing_kind:
        raise ConfigError(f'case {cfg["case"]!r} is driven by {case.forcing_kind}, the forcing '
                          f'given is {forcing.kind}')
    if n_fluid == 0 and not getattr(case, 'allows_dry', False):
        raise ConfigError(f'case {cfg["case"]!r} with solver.dx = {cfg["solver.dx"]} m has no '
                          'fluid particles (dx too large for the geometry?)')
    probes = None
    if cfg['probes.points']:
        from isph_twin.core.probes import parse_points
        try:
            points = parse_points(cfg['probes.points'])
        except ValueError as e:
            raise ConfigError(f'probes.points: {e}') from None
        probes = _Probes(points, out_dir)
    setup_s = time.perf_counter() - t_build

    bar = _progress_bar(duration, cfg['case'], progress)

    def echo(msg):
        if bar is not None and not bar.disable:
            bar.write(msg, file=sys.stderr)
        else:
            log.warning(msg)

    warns = _Warnings(echo)
    sinks.echo = echo
    from isph_twin.core.health import WaterChecks
    checks = WaterChecks(getattr(case, 'limits', ()))

    def check(found):
        for msg in found:
            echo(f'state check failed: {msg}; the run will end as degraded')
    series = []
    # bed profiles at the case's comparison times (Mao's pipeline: 11, 18, 25 s)
    snap_times = sorted(getattr(case, 'profile_times', ())) if scour and out_dir else []
    iters, residuals, dts = [], [], []
    timings = {}
    amg_setups = 0
    nan = float('nan')
    last = {'dt': nan, 'ppe_iterations': nan, 'ppe_residual': nan, 'n_surface': nan}
    first_step_s = None
    t0 = time.perf_counter()

    def apply_forcing():
        if forcing is None:
            return
        try:
            forcing.apply(case, st.t)
        except ValueError as e:
            warns.add([f'input at t = {st.t:.6g} s refused ({e}); the previous input stays'],
                      st.step, st.t)

    def record():
        apply_forcing()         # the row shows the input that applies from t on
        row = {'t': float(st.t), 'step': int(st.step), 'wall_s': time.perf_counter() - t0}
        row.update(last)
        row['particles_outside'] = model.particles_outside()
        water_count['max'] = max(water_count['max'],
                                 int(np.count_nonzero(model.state.kind == sph.FLUID)))
        row.update({k: float(v) for k, v in case.observe(model).items()})
        if probes is not None:
            row.update(probes.row(model))
        if st.step > 0:
            check(checks.check_row(row, st.t))
        row['water_checks_ok'] = float(checks.state == 'ok')
        series.append(row)
        while snap_times and st.t >= snap_times[0] - 1e-9:
            write_profile_csv(os.path.join(out_dir, f'profile_{snap_times.pop(0):g}s.csv'), case)
        if live is not None:
            live.add(row)
        sinks.call('output', case, row)
        return row

    # series.csv grows while the run goes (rewritten complete at the end)
    live = None if out_dir is None else _LiveCsv(os.path.join(out_dir, 'series.csv'))
    status, message = 'ok', None
    apply_forcing()
    sinks.call('begin', case)
    record()
    next_out = st.t + interval
    try:
        while st.t < duration:
            reason = stop() if stop is not None else None
            if reason:
                status, message = 'interrupted', f'stopped by {reason} at t = {st.t:.6g} s'
                break
            apply_forcing()
            if sup is not None:
                res = sup.step()
                if res.state == supervision.ERROR:
                    f = sup.last_fault
                    raise SimulationDiverged(
                        f'the supervisor gave up after {sup.max_retries} retries: {f.kind}: '
                        f'{f.message}', kind=f.kind)
                if not res.ok:
                    f = res.fault
                    warns.add([f'fault {f.kind}: rolled back to t = {res.rolled_back_to:.6g} s '
                               f'and retried with a smaller step'], st.step, st.t)
                    st = model.state
                    continue
                info = res.step
            elif tw is not None:
                info = tw.step()
            else:
                info = model.step()
            if first_step_s is None:
                first_step_s = time.perf_counter() - t0     # includes numba compilation
            st = model.state
            last = {'dt': float(info.dt), 'ppe_iterations': int(info.ppe_iterations),
                    'ppe_residual': float(info.ppe_residual), 'n_surface': int(info.n_surface)}
            iters.append(info.ppe_iterations)
            residuals.append(info.ppe_residual)
            dts.append(info.dt)
            amg_setups += bool(info.amg_setup)
            for k, v in info.timings.items():
                timings[k] = timings.get(k, 0.0) + v
            warns.add(info.warnings, st.step, st.t)
            if not getattr(info, 'idle', False):
                check(checks.check_step(info, st.t))
            if ck is not None:
                ck.maybe_save()
            sinks.call('step', case, info, time.perf_counter() - t0)
            if probes is not None:
                probes.sample(model)
            if st.t >= next_out - 1e-12 * max(1.0, duration):
                record()
                while next_out <= st.t + 1e-12 * max(1.0, duration):
                    next_out += interval
            if bar is not None:
                bar.update(min(st.t, duration) - bar.n)
                if st.step % 10 == 0:
                    bar.set_postfix_str(f'step {st.step}, dt {info.dt:.2e} s, '
                                        f'ppe {info.ppe_iterations}', refresh=False)
    except SimulationDiverged as e:
        status, message = 'diverged', str(e)
    except MemoryError:
        # typically a particle far outside the domain blowing up the cell list
        status, message = 'failed', (
            f'out of memory at step {st.step}, t = {st.t:.6g} s '
            f'({model.particles_outside()} particles outside the domain bounds)')
    except KeyboardInterrupt:
        status, message = 'interrupted', f'interrupted by the user at t = {st.t:.6g} s'
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    st = model.state
    if status == 'ok' and series[-1]['step'] != st.step:
        record()
    elif status == 'interrupted' and series[-1]['step'] == st.step:
        pass
    elif status != 'ok':
        # the state may be non-finite after a divergence: record it without observe() failing
        try:
            record()
        except (ValueError, FloatingPointError):
            pass
    if live is not None:
        live.close()
    if probes is not None:
        probes.close()
    if ck is not None and cfg['checkpoint.on_exit'] and status in ('ok', 'interrupted'):
        from isph_twin.twin.checkpoint import CheckpointError
        try:
            ck.save()
        except CheckpointError as e:
            echo(f'final checkpoint not written: {e}')
    if status == 'ok' and checks.state != 'ok':
        status = 'degraded'
        message = 'the state stopped being water: ' + '; '.join(checks.reasons)
        echo(f'status degraded: {message}')
    sinks.call('end', case, series[-1], status)

    steps = len(iters)
    sim_time = float(st.t)
    final = {k: v for k, v in series[-1].items()
             if k not in ('t', 'step', 'wall_s', 'dt', 'ppe_iterations', 'ppe_residual',
                          'n_surface', 'particles_outside')}
    summary = {
        'case': cfg['case'],
        'status': status,
        'message': message,
        'started': started.isoformat(timespec='seconds'),
        'duration': duration,
        'simulated_time': sim_time,
        'steps': steps,
        'particles': int(st.n),
        # water particles at the end (a field twin starts dry: 0 at t = 0), at the start and
        # the most at any output
        'fluid_particles': int(np.count_nonzero(case.model.state.kind == sph.FLUID)),
        'fluid_particles_initial': water_count['initial'],
        'fluid_particles_max': water_count['max'],
        'setup_time_s': setup_s,
        'wall_time_s': wall,
        'first_step_s': first_step_s,
        'real_time_factor': sim_time / wall if wall > 0 else None,
        'particle_steps_per_s': st.n * steps / wall if wall > 0 else None,
        'ms_per_step': 1e3 * wall / steps if steps else None,
        'timings_ms_per_step': {k: 1e3 * v / steps for k, v in timings.items()} if steps else {},
        'dt_min': min(dts) if dts else None,
        'dt_max': max(dts) if dts else None,
        'ppe_iterations_mean': float(np.mean(iters)) if iters else None,
        'ppe_iterations_max': int(max(iters)) if iters else None,
        'ppe_residual_max': float(max(residuals)) if residuals else None,
        'amg_setups': amg_setups,
        'particles_outside': series[-1].get('particles_outside', 0),
        'particles_left': checks.particles_left,
        'warnings': warns.summary(),
        'checks': checks.report(),
        'final': final,
        'case_info': case.info,
        'config': cfg,
        'out_dir': None if out_dir is None else os.path.abspath(out_dir),
    }
    if scour:
        summary['scour'] = scour_summary(case)
        if forcing is not None:
            summary['forcing'] = forcing.describe()
    if case.name == 'pipeline_scour':
        summary['validation'] = pipeline_comparison(series)
    if probes is not None:
        summary['probes'] = probes.summary()
    loads = load_summary(tw.load_peaks, case) if tw is not None else {}
    if loads:
        summary['loads'] = loads
    if sup is not None:
        summary['supervisor'] = sup.diagnostics()
    if cfg['checkpoint.dir'] or cfg['checkpoint.resume']:
        summary['checkpoint'] = {
            'resumed_from': resumed, 'dir': None if ck is None else ck.dir,
            'saved': 0 if ck is None else ck.saved,
            'last_path': None if ck is None else ck.last_path,
            'errors': 0 if ck is None else ck.errors,
            'last_error': None if ck is None else ck.last_error}
    sinks.close()
    if sinks.items:
        summary['outputs'] = sinks.report()
    summary = _jsonable(summary)
    if out_dir is not None:
        write_outputs(out_dir, summary, series, case)
    return summary


def _checkpointed_twin(cfg):
    """(twin, checkpointer or None, resume info or None) for a run with checkpoint.dir or
    checkpoint.resume: a :class:`isph_twin.twin.twin.Twin` (scour cases only), restored from the
    checkpoint (a file, or the newest in a folder) when asked. ConfigError for a refused
    checkpoint or folder."""
    from isph_twin.twin.checkpoint import CheckpointError
    from isph_twin.twin.checkpoint import Checkpointer
    from isph_twin.twin.checkpoint import latest
    from isph_twin.twin.checkpoint import restore_into
    from isph_twin.twin.twin import SCOUR_CASES
    from isph_twin.twin.twin import Twin
    if cfg['case'] not in SCOUR_CASES:
        raise ConfigError(f'checkpoints (checkpoint.dir, checkpoint.resume) are for the scour '
                          f'cases ({", ".join(SCOUR_CASES)}), not {cfg["case"]!r}')
    tw = Twin(cfg)
    resumed = None
    try:
        spec = cfg['checkpoint.resume']
        if spec:
            path = latest(spec) if os.path.isdir(spec) else spec
            if path is None:
                raise CheckpointError(f'{spec}: no checkpoint_NNNNNN.npz in this folder')
            meta = restore_into(tw, path)
            resumed = {'path': os.path.realpath(path), 't': meta['t'], 'step': meta['step']}
        ck = None
        if cfg['checkpoint.dir']:
            ck = Checkpointer(tw, cfg['checkpoint.dir'], every_s=cfg['checkpoint.every'],
                              keep=cfg['checkpoint.keep'])
    except CheckpointError as e:
        raise ConfigError(str(e)) from None
    return tw, ck, resumed


def _progress_bar(duration, name, progress):
    if not progress:
        return None
    from tqdm import tqdm
    # disable=None: tqdm switches itself off when stderr is not a terminal
    return tqdm(total=float(duration), desc=name, file=sys.stderr, disable=None,
                mininterval=0.5, unit='s',
                bar_format='{desc}: {percentage:3.0f}%|{bar}| t = {n:.4g}/{total:.4g} s '
                           '[{elapsed}<{remaining}{postfix}]')


# ---------------------------------------------------------------------------------- outputs
def write_outputs(out_dir, summary, series, case):
    """summary.json, series.csv and the plots (config.yaml is written before the run)."""
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, 'summary.json'), 'w', encoding='utf-8') as f:
        json.dump(summary, f, indent=2)
        f.write('\n')
    write_series_csv(os.path.join(out_dir, 'series.csv'), series)
    plot_particles(os.path.join(out_dir, 'particles.png'), case)
    plot_series(os.path.join(out_dir, 'series.png'), series, case.name)
    if case.name == 'dam_break':
        plot_dam_break_front(os.path.join(out_dir, 'front.png'), series, case)
    if case.name == 'pipeline_scour':
        plot_pipeline_scour(os.path.join(out_dir, 'scour_vs_mao1986.png'), series, case)
    if hasattr(case, 'bed'):
        write_profile_csv(os.path.join(out_dir, 'profile.csv'), case)
        plot_profile(os.path.join(out_dir, 'profile.png'), case)
        plot_scour_series(os.path.join(out_dir, 'scour.png'), series, case)


def scour_summary(case):
    """Maximum scour depth and position, ridge height, hole width and the sand balance."""
    x, zb, zb0 = case.bed.profile()
    depth = zb0 - zb
    sc = case.bed.scour()
    k = int(np.argmax(depth))
    # width of the hole at half its depth, around the deepest point
    width = None
    if depth[k] > 0.0:
        half = depth >= 0.5 * depth[k]
        lo = k
        while lo > 0 and half[lo - 1]:
            lo -= 1
        hi = k
        while hi < depth.size - 1 and half[hi + 1]:
            hi += 1
        width = float(x[hi] - x[lo] + case.bed.dx)
    n0, n = case.bed.n_initial, case.bed.n_total()
    return {'max_depth': sc['max_depth'], 'x_at_max': sc['x_at_max'],
            'bottom_reached': sc['bottom_reached'],
            'max_depth_meaning': ('at least (the hole reached the bottom of the sand layer)'
                                  if sc['bottom_reached'] else 'the depth of the hole'),
            'resolution_error': sc['resolution_error'],
            'max_ridge': sc['max_ridge'], 'width_at_half_depth': width,
            'sand_initial': n0, 'sand_now': n, 'sand_mass_error': (n - n0) / n0,
            'suspended': case.bed.n_suspended(), 'exported': case.bed.exported,
            'bed_events': dict(case.bed.counts), 'idle_time': case.idle_time,
            'u_bc_flat': case.bed.u_bc_flat, 'fall_velocity': case.bed.ws}


def write_profile_csv(path, case):
    """x, initial bed, current bed, scour depth (initial - current) [m]."""
    x, zb, zb0 = case.bed.profile()
    with open(path, 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(['x', 'zb0', 'zb', 'scour_depth'])
        for row in zip(x, zb0, zb, zb0 - zb):
            w.writerow([repr(float(v)) for v in row])


def plot_profile(path, case):
    """Initial and current bed profile over the particles."""
    from isph_twin.core import sph
    x, zb, zb0 = case.bed.profile()
    st = case.state
    fig = _figure(9.0, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    for k, colour, label in ((sph.SAND, 'tan', 'bed sand'), (sph.SUSPENDED, 'saddlebrown',
                                                             'suspended sand'),
                             (sph.ROCK, '0.35', 'rock')):
        m = st.kind == k
        if m.any():
            ax.scatter(st.pos[m, 0], st.pos[m, 1], s=2, c=colour, linewidths=0, label=label)
    ax.step(x, zb0, where='mid', color='k', ls='--', lw=1, label='initial bed')
    ax.step(x, zb, where='mid', color='C3', lw=1.5, label=f'bed at t = {st.t:.3g} s')
    for g in case.geometry():
        ax.plot(g[:, 0], g[:, 1], color='0.4', lw=1)
    sc = case.bed.scour()
    least = 'at least ' if sc['bottom_reached'] else ''
    ax.set_title(f'{case.name}: max scour {least}{100 * sc["max_depth"]:.1f} cm at x = '
                 f'{sc["x_at_max"]:.3f} m, t = {st.t:.3g} s')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('z [m]')
    lo = min(float(zb.min()), float(zb0.min())) - 3 * case.bed.dx
    hi = max(float(zb.max()), float(zb0.max())) + 5 * case.bed.dx
    ax.set_ylim(lo, hi)
    ax.set_xlim(float(x[0]) - case.bed.dx, float(x[-1]) + case.bed.dx)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='lower right', fontsize='small', markerscale=4)
    fig.tight_layout()
    fig.savefig(path)


def plot_scour_series(path, series, case):
    """Maximum scour depth and its position against time, with the driving input."""
    t = np.array([r['t'] for r in series])
    fig = _figure(8.0, 6.0)
    axes = [fig.add_subplot(3, 1, 1)]
    axes += [fig.add_subplot(3, 1, k, sharex=axes[0]) for k in (2, 3)]
    for ax, key, label in zip(axes, ('max_depth', 'x_at_max', 'drive'),
                              ('max scour depth [m]', 'x of max depth [m]',
                               'input (' + case.forcing_kind + ')')):
        ax.plot(t, [r.get(key, np.nan) for r in series], '.-', ms=3)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f'{case.name}: scour against time')
    axes[-1].set_xlabel('t [s]')
    fig.tight_layout()
    fig.savefig(path)


def load_summary(peaks, case):
    """The extremes of the load and seepage outputs (:attr:`Twin.load_peaks`, sampled after
    every step), with their units, or {} for a case without them."""
    from isph_twin.core.loads import FS_CAP
    from isph_twin.core.loads import LOAD_UNITS
    rep = {k: dict(v, unit=LOAD_UNITS[k]) for k, v in peaks.report().items()
           if v['max'] is not None}
    if not rep:
        return {}
    out = {'sampled': 'after every step', **rep}
    if 'piping_safety_factor' in rep:
        out['piping_safety_factor']['cap'] = FS_CAP
        out['piping_safety_factor']['meaning'] = (
            f'i_c / i_exit; {FS_CAP:g} where i_exit <= i_c / {FS_CAP:g} (also no or downward '
            'seepage)')
        out['i_crit'] = float(case.bed.i_crit)
    if 'load' in getattr(case, 'info', {}):
        out['load_model'] = case.info['load']
    return out


class _Probes:
    """``probes.csv``: the pressure at the points of ``probes.points`` after every step
    (:func:`isph_twin.core.probes.probe_pressure`; a step the supervisor rolls back stays in
    the file, and the time column then goes back), and each probe's maximum with its time."""

    def __init__(self, points, out_dir):
        self.points = points
        self.max = np.full(len(points), -np.inf)
        self.t_max = np.zeros(len(points))
        self.rows = 0
        self._f = self._w = None
        if out_dir is not None:
            self._f = open(os.path.join(out_dir, 'probes.csv'), 'w', newline='',
                           encoding='utf-8')
            self._w = csv.writer(self._f)
            self._w.writerow(['t'] + [f'p{k}' for k in range(len(points))])

    def sample(self, model):
        from isph_twin.core.probes import probe_pressure
        p = probe_pressure(model, self.points)
        t = float(model.state.t)
        up = p > self.max
        self.max[up] = p[up]
        self.t_max[up] = t
        self.rows += 1
        if self._w is not None:
            self._w.writerow([repr(t)] + [repr(float(v)) for v in p])
            if self.rows % 200 == 0:
                self._f.flush()

    def row(self, model):
        """The pressures now as series columns probe_0, probe_1, ... [Pa] (gauge)."""
        from isph_twin.core.probes import probe_pressure
        p = probe_pressure(model, self.points)
        return {f'probe_{k}': float(v) for k, v in enumerate(p)}

    def summary(self):
        return {'file': 'probes.csv', 'columns': 't [s], p0.. [Pa] (gauge)',
                'points': self.points.tolist(), 'samples': self.rows,
                'max_Pa': [float(v) if np.isfinite(v) else None for v in self.max],
                't_at_max_s': self.t_max.tolist()}

    def close(self):
        if self._f is not None:
            self._f.close()
            self._f = None


class _LiveCsv:
    def __init__(self, path):
        self._f = open(path, 'w', newline='', encoding='utf-8')
        self._w = None

    def add(self, row):
        if self._w is None:
            self._w = csv.DictWriter(self._f, fieldnames=list(row), extrasaction='ignore')
            self._w.writeheader()
        self._w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
        self._f.flush()

    def close(self):
        self._f.close()


def write_series_csv(path, series):
    keys = []
    for row in series:
        keys += [k for k in row if k not in keys]
    with open(path, 'w', newline='', encoding='utf-8') as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for row in series:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})


def _figure(width, height):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width, height), dpi=120)
    FigureCanvasAgg(fig)
    return fig


def plot_particles(path, case):
    """Final particles: fluid coloured by pressure, walls grey, equal aspect, axes in m."""
    from isph_twin.core import sph
    st = case.model.state
    pos = st.pos
    ok = np.isfinite(pos).all(axis=1)
    lo, hi = pos[ok].min(axis=0), pos[ok].max(axis=0)
    if case.model.bounds is not None:        # a particle that flew off must not shrink the view
        x0, x1, z0, z1 = case.model.bounds
        lo, hi = np.maximum(lo, (x0, z0)), np.minimum(hi, (x1, z1))
        ok &= (pos[:, 0] >= lo[0]) & (pos[:, 0] <= hi[0]) & (pos[:, 1] >= lo[1]) & (
            pos[:, 1] <= hi[1])
    span = np.maximum(hi - lo, 1e-12)
    width = 9.0
    height = float(np.clip(width * 0.8 * span[1] / span[0] + 1.2, 2.5, 10.0))
    fig = _figure(width, height)
    ax = fig.add_subplot(1, 1, 1)
    dx = case.model.dx
    # marker area ~ one lattice cell in points^2 (axes about 75 % of the figure width)
    pts_per_m = min(0.75 * width * 72 / span[0], 0.8 * height * 72 / span[1])
    size = max(0.05, (0.9 * dx * pts_per_m) ** 2)
    wall = ok & (st.kind == sph.WALL)
    ax.scatter(pos[wall, 0], pos[wall, 1], s=size, c='0.6', marker='s', linewidths=0,
               label='wall')
    sand = ok & ((st.kind == sph.SAND) | (st.kind == sph.SUSPENDED))
    if sand.any():
        ax.scatter(pos[sand, 0], pos[sand, 1], s=size, c='tan', linewidths=0, label='sand')
    fluid = ok & (st.kind == sph.FLUID) & np.isfinite(st.p)
    if fluid.any():
        p = st.p[fluid]
        sc = ax.scatter(pos[fluid, 0], pos[fluid, 1], s=size, c=p, cmap='viridis',
                        vmin=min(0.0, float(p.min())), vmax=max(float(p.max()), 1e-12),
                        linewidths=0)
        fig.colorbar(sc, ax=ax, label='pressure p [Pa]', shrink=0.9)
    ax.set_aspect('equal')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('z [m]')
    ax.set_title(f'{case.name}: t = {st.t:.4g} s, {st.n} particles')
    fig.tight_layout()
    fig.savefig(path)


def plot_series(path, series, name):
    """One panel per observed quantity (plus dt and PPE iterations) against t."""
    skip = {'t', 'step', 'wall_s', 'T', 'n_surface', 'particles_outside', 'ppe_residual'}
    keys = [k for k in series[0] if k not in skip] if series else []
    keys = [k for k in keys if k not in ('dt', 'ppe_iterations')] + ['dt', 'ppe_iterations']
    t = np.array([r['t'] for r in series])
    fig = _figure(8.0, 1.6 * len(keys) + 1.0)
    axes = [fig.add_subplot(len(keys), 1, 1)]
    axes += [fig.add_subplot(len(keys), 1, i + 1, sharex=axes[0]) for i in range(1, len(keys))]
    for ax, k in zip(axes, keys):
        y = np.array([r.get(k, np.nan) for r in series], dtype=float)
        ax.plot(t, y, '.-', ms=3)
        ax.set_ylabel(k)
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f'{name}: recorded series')
    axes[-1].set_xlabel('t [s]')
    fig.tight_layout()
    fig.savefig(path)


def plot_dam_break_front(path, series, case):
    """Surge front x_f/a against T = t sqrt(2g/a), with the measured fronts."""
    from isph_twin.cases import validation_data
    fig = _figure(7.0, 5.0)
    ax = fig.add_subplot(1, 1, 1)
    for name, marker in zip(validation_data.names('surge_front'), 'osd^'):
        T, Z = validation_data.load(name)
        ax.plot(T, Z, marker, mfc='none', label=validation_data.label(name))
    T = [r['T'] for r in series]
    res = case.info['a'] / case.info['dx']
    ax.plot(T, [r['front'] for r in series], 'k-', label=f'ISPH, dx = a/{res:.0f}')
    ax.axhline(case.info['tank_length'] / case.info['a'], color='0.5', ls='--', lw=1,
               label='right wall')
    ax.set_xlabel('T = t sqrt(2g/a)')
    ax.set_ylabel('front position x_f / a')
    ax.set_title('dam break: surge front')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper left', fontsize='small')
    fig.tight_layout()
    fig.savefig(path)


# Mao (1986) comparison bands (issue: S/D within 20 % for 5 s <= t <= 30 s, plateau within 15 %)
MAO_WINDOW = (5.0, 30.0)
MAO_BAND = 0.20
MAO_PLATEAU = (36.0, 0.91, 0.15)         # from t [s], measured S/D, band


def pipeline_comparison(series):
    """The model's S/D(t) against Mao's measurement: relative errors at the measured times in
    MAO_WINDOW that the run reached, and the plateau (mean S/D after 36 s) when it got there."""
    from isph_twin.cases import validation_data
    tm, sm = validation_data.load('mao1986')
    t = np.array([r['t'] for r in series])
    s = np.array([r.get('S_over_D', np.nan) for r in series])
    lo, hi = MAO_WINDOW
    use = (tm >= lo) & (tm <= min(hi, float(t[-1])))
    out = {'data': 'Mao 1986 (isph_twin/data/mao1986_pipeline_max_scour_depth.txt)',
           'window_s': [lo, hi], 'band': MAO_BAND, 'points': int(use.sum())}
    if use.any():
        model = np.interp(tm[use], t, s)
        rel = (model - sm[use]) / sm[use]
        k = int(np.argmax(np.abs(rel)))
        out.update(mean_relative_error=float(rel.mean()),
                   worst_relative_error=float(rel[k]), worst_at_s=float(tm[use][k]),
                   within_band=bool(np.all(np.abs(rel) <= MAO_BAND)),
                   model_at={f'{v:g}': float(np.interp(v, t, s))
                             for v in (5.0, 11.0, 18.0, 25.0, 30.0) if v <= t[-1]})
    t_p, s_p, band = MAO_PLATEAU
    if t[-1] >= t_p + 5.0:
        plateau = float(np.nanmean(s[t >= t_p]))
        out['plateau'] = {'model': plateau, 'measured': s_p, 'band': band,
                          'within_band': bool(abs(plateau - s_p) <= band * s_p)}
    return out


def plot_pipeline_scour(path, series, case):
    """S/D(t) of the run with Mao's measurement and its +-20 % band."""
    from isph_twin.cases import validation_data
    tm, sm = validation_data.load('mao1986')
    fig = _figure(7.0, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    ax.fill_between(tm, (1 - MAO_BAND) * sm, (1 + MAO_BAND) * sm, color='0.85',
                    label=f'measured +-{100 * MAO_BAND:.0f} %')
    ax.plot(tm, sm, 'ko', mfc='none', ms=4, label=validation_data.label('mao1986'))
    t = [r['t'] for r in series]
    ax.plot(t, [r.get('S_over_D', np.nan) for r in series], 'C3-',
            label=f'ISPH, D/dx = {case.info["D_over_dx"]:.0f}')
    ax.axvspan(*MAO_WINDOW, color='C0', alpha=0.05)
    ax.set_xlabel('t [s]')
    ax.set_ylabel('S/D (maximum scour depth / pipe diameter)')
    ax.set_title('scour below a pipeline (Mao 1986): D = 5 cm, U = '
                 f'{case.info["U"]:.2f} m/s')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='lower right', fontsize='small')
    fig.tight_layout()
    fig.savefig(path)
