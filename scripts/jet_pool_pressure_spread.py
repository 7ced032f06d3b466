"""How much of the gravel jet's pool-pressure pulse is chance? The spread over runs whose water
starts a hair apart.

    .venv/bin/python scripts/jet_pool_pressure_spread.py --seeds 0 1 2 3 4 5 6

The set-up of ``test_scour_cases.py::test_jet_below_threshold_moves_nothing`` (the reduced
vertical jet, B = 0.1 m, u0 = 0.74 m/s, over 2 cm gravel that never moves, dx = 1 cm, dt = 1 ms,
3 s). Seed 0 runs it as it is; any other seed first moves every water particle by a uniform
random amount of at most ``--jitter`` metres (default 1e-9) in x and z. Each run prints the
pool's pressure 0.3 m either side of the axis, 0.1 m above the bed, against hydrostatic below
the pool level, over the steps from 1 s: median, 99th percentile and largest deviation, the
steps beyond 0.5 kPa, and the bed's events. The test's bounds were set from this spread
(2026-12-24, seven runs: largest 817-2,007 Pa, 99th percentiles 499-790 Pa).
"""

import argparse

import numpy as np

import isph_twin  # noqa: F401  (thread-runtime defaults before numpy is imported)
from isph_twin import params
from isph_twin.cases import build
from isph_twin.core import sph


def gravel_jet_config():
    """The configuration of the test's gravel jet."""
    cfg = params.defaults()
    cfg.update({'case': 'vertical_jet', 'solver.dx': 0.01, 'solver.dt': 0.001,
                'vertical_jet.nozzle_width': 0.1, 'vertical_jet.tank_width': 0.8,
                'vertical_jet.bed_depth': 0.08, 'vertical_jet.water_depth': 0.7,
                'vertical_jet.ramp_time': 0.3,
                'sand.grain_diameter': 0.02, 'sand.grain_density': 2650.0})
    return params.validate(cfg)


def run(seed, jitter, t_end=3.0):
    cfg = gravel_jet_config()
    case = build('vertical_jet', cfg)
    st = case.model.state
    if seed:
        water = st.kind == sph.FLUID
        rng = np.random.default_rng(seed)
        st.pos[water] += rng.uniform(-jitter, jitter, (int(water.sum()), 2))
    rho_g = cfg['solver.rho0'] * 9.81
    far, when = [], []
    while case.t < t_end:
        case.step()
        if case.t >= 1.0:
            far += [case.pool_pressure_excess(xc, 0.1) for xc in (-0.3, 0.3)]
            when += [case.t, case.t]
    far = np.abs(far)
    k = int(np.argmax(far))
    rho_g_h = rho_g * case.info['water_depth']
    print(f'seed {seed}: median {np.median(far):.0f} Pa, 99th percentile '
          f'{np.percentile(far, 99):.0f} Pa, largest {far[k]:.0f} Pa '
          f'({far[k] / rho_g_h:.3f} rho g H) at t = {when[k]:.3f} s; '
          f'{int((far > 500.0).sum())} of {far.size} samples beyond 0.5 kPa; '
          f'bed events {case.bed.counts}', flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    ap.add_argument('--jitter', type=float, default=1e-9, help='largest shift [m]')
    args = ap.parse_args(argv)
    for seed in args.seeds:
        run(seed, args.jitter)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
