"""Throughput benchmark of the ISPH step on the dam-break case at a few particle counts, and
of the twin's whole step on a twin configuration.

Dam break (:func:`bench`): for each target size the spacing dx is chosen so that fluid + wall
particles come close to the target; ``warmup`` steps run untimed (numba compilation, first
multigrid setup, and the column starts to collapse), then ``repeats`` blocks of ``steps`` steps
are timed; the figures are the medians over the blocks.

Twin configuration (:func:`bench_case`, ``isph-twin bench --case CONFIG``): the
:class:`~isph_twin.twin.twin.Twin` of a configuration file (the seawall's water level or the
jet's inflow as configured) steps untimed until the flow is established (``warmup_s``
simulated seconds), then ``repeats`` blocks of ``steps`` :meth:`Twin.step` calls are timed:
median ms per step over the blocks and its split into the ISPH step's phases, the bed update
and the rest of the twin's step (inlet, outlet, the step report). ``isph-twin bench`` calls
both.
"""

import datetime
import math
import os
import platform
import time

import numpy as np

from isph_twin import params

DEFAULT_PARTICLES = (10000, 30000, 114000)
# simulated seconds a twin configuration runs untimed before :func:`bench_case` times it: the
# seawall twin's overflow is established by then (after 2 s its ground is still mostly dry)
CASE_WARMUP_S = 10.0


def _cpu_model():
    try:
        with open('/proc/cpuinfo', 'r', encoding='utf-8') as f:
            for line in f:
                if line.lower().startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info():
    """CPU, cores, numba threading and library versions."""
    import numba
    import pyamg
    import scipy
    try:
        layer = numba.threading_layer()
    except ValueError:          # no parallel region has run yet
        layer = os.environ.get('NUMBA_THREADING_LAYER', 'default') + ' (not yet initialised)'
    try:
        affinity = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        affinity = os.cpu_count()
    return {
        'cpu': _cpu_model(),
        'nproc': affinity,
        'cpu_count': os.cpu_count(),
        'numba_threads': numba.get_num_threads(),
        'numba_threading_layer': layer,
        'python': platform.python_version(),
        'platform': platform.platform(),
        'numpy': np.__version__,
        'numba': numba.__version__,
        'scipy': scipy.__version__,
        'pyamg': pyamg.__version__,
    }


def _estimate_dx(target, cfg):
    """Spacing for about ``target`` particles: fluid (a/dx)(n^2 a/dx) plus the tank walls."""
    from isph_twin.core import geometry as geo
    a = cfg['dam_break.width']
    n2 = cfg['dam_break.height_ratio']
    length = cfg['dam_break.tank_length']
    layers = geo.wall_layers(1.0, cfg['solver.h_factor'])
    # N(u = 1/dx) = n2 a^2 u^2 + layers (length + 6 n2) a u + 4 layers^2  (side walls 1.5 n2 a
    # high and two supports thick, geo.tank(overflow=True))
    qa = n2 * a * a
    qb = layers * (length + 6.0 * n2) * a
    qc = 4.0 * layers * layers - target
    u = (-qb + math.sqrt(qb * qb - 4.0 * qa * qc)) / (2.0 * qa)
    return 1.0 / u


def build_for(target, cfg=None, tries=4):
    """Dam-break case whose particle count is close to ``target``; returns (case, dx)."""
    from isph_twin import cases
    cfg = {**params.defaults(), **(cfg or {}), 'case': 'dam_break'}
    dx = _estimate_dx(target, cfg)
    best = None
    for _ in range(tries):
        cfg['solver.dx'] = dx
        case = cases.build('dam_break', cfg)
        n = case.model.state.n
        if best is None or abs(n - target) < abs(best[0].model.state.n - target):
            best = (case, dx)
        if abs(n - target) <= 0.01 * target:
            break
        dx *= math.sqrt(n / target)
    return best


def _median_blocks(blocks):
    """Medians over timed blocks, each a dict {'ms_per_step', 'split_ms_per_step': {...}}."""
    keys = blocks[0]['split_ms_per_step']
    return (float(np.median([b['ms_per_step'] for b in blocks])),
            {k: float(np.median([b['split_ms_per_step'][k] for b in blocks])) for k in keys})


def bench_one(target, steps=20, warmup=10, cfg=None, repeats=1):
    """Time ``repeats`` blocks of ``steps`` steps after ``warmup`` untimed ones at about
    ``target`` particles (medians over the blocks)."""
    from isph_twin.core import sph
    from isph_twin.core.solver import SimulationDiverged
    t_build = time.perf_counter()
    case, dx = build_for(target, cfg)
    build_s = time.perf_counter() - t_build
    model = case.model
    st = model.state
    res = {'target': int(target), 'particles': int(st.n),
           'fluid_particles': int(np.count_nonzero(st.kind == sph.FLUID)),
           'dx': dx, 'a_over_dx': case.info['a'] / dx, 'build_s': build_s,
           'warmup_steps': int(warmup), 'steps': int(steps), 'status': 'ok'}
    try:
        t0 = time.perf_counter()
        for _ in range(warmup):
            model.step()
        res['warmup_s'] = time.perf_counter() - t0
        t_start = model.state.t
        iters, setups, blocks = [], 0, []
        for _ in range(repeats):
            split = {'neighbours': 0.0, 'assembly': 0.0, 'solve': 0.0, 'rest': 0.0}
            t0 = time.perf_counter()
            for _ in range(steps):
                info = model.step()
                iters.append(info.ppe_iterations)
                setups += bool(info.amg_setup)
                for k, v in info.timings.items():
                    split[k] = split.get(k, 0.0) + v
            wall = time.perf_counter() - t0
            blocks.append({'ms_per_step': 1e3 * wall / steps,
                           'split_ms_per_step': {k: 1e3 * v / steps for k, v in split.items()}})
    except SimulationDiverged as e:
        res.update(status='diverged', message=str(e))
        return res
    sim = model.state.t - t_start
    wall = sum(b['ms_per_step'] for b in blocks) * steps / 1e3
    ms, split = _median_blocks(blocks)
    tscale = case.info['tscale']
    res.update({
        'repeats': int(repeats),
        'wall_s': wall,
        'ms_per_step': ms,
        'ms_per_step_repeats': [b['ms_per_step'] for b in blocks],
        'particle_steps_per_s': 1e3 * st.n / ms,
        'mean_ppe_iterations': float(np.mean(iters)),
        'max_ppe_iterations': int(max(iters)),
        'amg_setups': setups,
        'split_ms_per_step': split,
        'simulated_s': sim,
        'mean_dt': sim / (steps * repeats),
        'real_time_factor': sim / wall,
        'T_start': t_start * tscale,
        'T_end': model.state.t * tscale,
    })
    return res


def bench(particles=DEFAULT_PARTICLES, steps=20, warmup=10, cfg=None, log=None, repeats=1):
    """Benchmark the dam break at each target size; returns a JSON-ready dict."""
    if steps < 1 or warmup < 0 or repeats < 1:
        raise ValueError('steps and repeats must be >= 1 and warmup >= 0')
    results = []
    for target in particles:
        if log:
            log(f'bench: ~{target} particles, {warmup} warm-up + {repeats} x {steps} timed '
                'steps ...')
        r = bench_one(target, steps, warmup, cfg, repeats)
        if log:
            log(f'bench: {r["particles"]} particles: '
                + (f'{r["ms_per_step"]:.1f} ms/step' if r['status'] == 'ok' else r['status']))
        results.append(r)
    return {
        'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'case': 'dam_break',
        'steps': int(steps),
        'warmup': int(warmup),
        'repeats': int(repeats),
        'machine': machine_info(),
        'results': results,
    }


# the split of a twin step: the ISPH step's phases, the bed update, and the rest of the step
CASE_PHASES = ('neighbours', 'assembly', 'solve', 'rest', 'bed', 'twin')


def bench_case(config, steps=50, repeats=5, warmup_s=CASE_WARMUP_S, log=None,
               max_warmup_steps=100000):
    """Benchmark the twin's step on the configuration file ``config`` (see the module
    docstring); returns a JSON-ready dict like :func:`bench`'s with one result."""
    from isph_twin.twin.twin import Twin
    if steps < 1 or repeats < 1 or not warmup_s >= 0.0:
        raise ValueError('steps and repeats must be >= 1 and warmup_s >= 0')
    cfg = params.load_config(config)
    t_build = time.perf_counter()
    tw = Twin(cfg)
    build_s = time.perf_counter() - t_build
    case = tw.case
    if tw.forcing_kind == 'water_level':
        tw.set_water_level(float(tw.cfg['seawall.water_level']))
    res = {'config': str(config), 'case': tw.cfg['case'], 'dx': tw.dx, 'build_s': build_s,
           'warmup_s': float(warmup_s), 'steps': int(steps), 'repeats': int(repeats),
           'status': 'ok'}
    bed_s = [0.0]
    update = case.bed.update

    def timed_update(dt):
        a = time.perf_counter()
        try:
            return update(dt)
        finally:
            bed_s[0] += time.perf_counter() - a

    from isph_twin.core.solver import SimulationDiverged
    if log:
        log(f'bench: {config}: warm-up to t = {warmup_s} s, then {repeats} x {steps} timed '
            'steps ...')
    try:
        t0 = time.perf_counter()
        n_warm = 0
        while tw.t < warmup_s and n_warm < max_warmup_steps:
            tw.step()
            n_warm += 1
        res['warmup_steps'] = n_warm
        res['warmup_wall_s'] = time.perf_counter() - t0
        case.bed.update = timed_update
        t_start = tw.t
        iters, setups, idle, blocks, n = [], 0, 0, [], []
        for _ in range(repeats):
            split = dict.fromkeys(CASE_PHASES, 0.0)
            bed_s[0] = 0.0
            wall = 0.0
            for _ in range(steps):
                a = time.perf_counter()
                r = tw.step()
                wall += time.perf_counter() - a
                iters.append(r.ppe_iterations)
                setups += r.amg_setup
                idle += r.idle
                n.append(r.n_particles)
                for k, v in r.timings.items():
                    split[k] = split.get(k, 0.0) + v
            split['bed'] = bed_s[0]
            split['twin'] = wall - sum(v for k, v in split.items() if k != 'twin')
            blocks.append({'ms_per_step': 1e3 * wall / steps,
                           'split_ms_per_step': {k: 1e3 * v / steps for k, v in split.items()}})
    except SimulationDiverged as e:
        res.update(status='diverged', message=str(e))
    finally:
        case.bed.update = update
    if res['status'] == 'ok':
        ms, split = _median_blocks(blocks)
        sim = tw.t - t_start
        wall = sum(b['ms_per_step'] for b in blocks) * steps / 1e3
        res.update({
            'particles': int(np.median(n)),
            'particles_min': int(min(n)),
            'particles_max': int(max(n)),
            'ms_per_step': ms,
            'ms_per_step_repeats': [b['ms_per_step'] for b in blocks],
            'particle_steps_per_s': 1e3 * float(np.median(n)) / ms,
            'split_ms_per_step': split,
            'mean_ppe_iterations': float(np.mean(iters)),
            'max_ppe_iterations': int(max(iters)),
            'amg_setups': int(setups),
            'idle_steps': int(idle),
            'wall_s': wall,
            'simulated_s': sim,
            'mean_dt': sim / (steps * repeats),
            'real_time_factor': sim / wall,
            'T_start': t_start,
            'T_end': tw.t,
        })
        if log:
            log(f'bench: {res["particles"]} particles: {ms:.2f} ms/step (median of '
                f'{repeats})')
    return {
        'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'case': res['case'],
        'config': str(config),
        'steps': int(steps),
        'warmup_s': float(warmup_s),
        'repeats': int(repeats),
        'machine': machine_info(),
        'results': [res],
    }


def format_table(doc):
    """Readable table of a :func:`bench` result."""
    m = doc['machine']
    lines = [
        f'isph_twin bench, {doc["case"]}, {doc["date"]}',
        f'cpu: {m["cpu"]}, {m["nproc"]} cores, numba {m["numba"]} '
        f'({m["numba_threads"]} threads, {m["numba_threading_layer"]}), python {m["python"]}, '
        f'numpy {m["numpy"]}, scipy {m["scipy"]}, pyamg {m["pyamg"]}',
        f'{doc["warmup"]} warm-up steps (untimed), then {doc["steps"]} timed steps',
        '',
    ]
    head = ('particles', 'fluid', 'a/dx', 'ms/step', 'Mpart-step/s', 'ppe it', 'amg',
            'neigh', 'assem', 'solve', 'rest', 'RTF')
    lines.append(' '.join(f'{h:>12}' for h in head))
    for r in doc['results']:
        if r['status'] != 'ok':
            lines.append(f'{r["particles"]:>12} {r["fluid_particles"]:>12} {r["status"]}: '
                         f'{r.get("message", "")}')
            continue
        s = r['split_ms_per_step']
        cells = (f'{r["particles"]}', f'{r["fluid_particles"]}', f'{r["a_over_dx"]:.0f}',
                 f'{r["ms_per_step"]:.1f}', f'{r["particle_steps_per_s"] / 1e6:.3f}',
                 f'{r["mean_ppe_iterations"]:.1f}', f'{r["amg_setups"]}',
                 f'{s["neighbours"]:.1f}', f'{s["assembly"]:.1f}', f'{s["solve"]:.1f}',
                 f'{s["rest"]:.1f}', f'{r["real_time_factor"]:.2e}')
        lines.append(' '.join(f'{c:>12}' for c in cells))
    lines.append('')
    lines.append('neigh/assem/solve/rest: ms per step; RTF: simulated time / wall time')
    return '\n'.join(lines)


def format_case_table(doc):
    """Readable table of a :func:`bench_case` result."""
    m = doc['machine']
    (r,) = doc['results']
    lines = [
        f'isph_twin bench, {doc["config"]} ({doc["case"]}), {doc["date"]}',
        f'cpu: {m["cpu"]}, {m["nproc"]} cores, numba {m["numba"]} '
        f'({m["numba_threads"]} threads, {m["numba_threading_layer"]})',
        f'warm-up to t = {doc["warmup_s"]} s (untimed), then {doc["repeats"]} x '
        f'{doc["steps"]} timed steps (medians)',
        '',
    ]
    if r['status'] != 'ok':
        lines.append(f'{r["status"]}: {r.get("message", "")}')
        return '\n'.join(lines)
    s = r['split_ms_per_step']
    lines.append(f'{r["particles"]} particles, {r["ms_per_step"]:.3f} ms/step, '
                 f'{r["particle_steps_per_s"] / 1e6:.3f} Mpart-step/s, '
                 f'{r["mean_ppe_iterations"]:.1f} PPE it, {r["amg_setups"]} AMG setups, '
                 f'{r["idle_steps"]} idle steps, RTF {r["real_time_factor"]:.3g}')
    lines.append('ms per step: ' + ', '.join(f'{k} {s[k]:.3f}' for k in CASE_PHASES))
    return '\n'.join(lines)
