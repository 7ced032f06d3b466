"""The flow around the pipe of the pipeline case, every 0.5 s: what drives the gap flow and
what reaches the bed (issue 14).

    .venv/bin/python scripts/pipeline_flow_diagnostics.py --duration 8 [--set KEY=VALUE ...]

Prints, as means over the steps of the last 0.5 s: the pressure difference across the pipe at
its centre height (the water within 1.5 spacings of its upstream and downstream faces), the
velocity of the water in the tunnel under the pipe's axis (|x| < dx, below the underside),
the velocity of the water within 2 spacings of the bed 4 D upstream with the log law's value
there (the approach flow, ``pipeline.approach``), the near-bed velocity in the lee (R to 3 D
behind the pipe, within 2 spacings of the initial bed), the bed guard's corrections
(``sand.water_gap``), S/D and the bed's counters.
"""

import argparse
import time

import numpy as np

import isph_twin  # noqa: F401  (thread-runtime defaults before numpy is imported)
from isph_twin import cases
from isph_twin import params
from isph_twin.cli import parse_set
from isph_twin.core import sph


def sample(case):
    """(pressure difference [Pa], gap velocity, approach near-bed velocity, lee near-bed
    velocity [m/s]) of the present state."""
    st, dx = case.model.state, case.model.dx
    R, zc = 0.5 * case.D, case.zc
    mob = (st.kind == sph.FLUID) | (st.kind == sph.SUSPENDED)
    x, z, u, p = st.pos[mob, 0], st.pos[mob, 1], st.vel[mob, 0], st.p[mob]
    r = np.hypot(x, z - zc)
    face = (r < R + 1.5 * dx) & (np.abs(z - zc) < 0.3 * R)

    def mean(a, sel):
        return float(a[sel].mean()) if sel.any() else float('nan')

    return (mean(p, face & (x < -0.7 * R)) - mean(p, face & (x > 0.7 * R)),
            mean(u, (np.abs(x) < dx) & (z < zc - R)),
            mean(u, (np.abs(x + 4.0 * case.D) < dx) & (z < 2.0 * dx)),
            mean(u, (x > R) & (x < 3.0 * case.D) & (z < 2.0 * dx)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--config', default='config/pipeline_scour.yaml')
    ap.add_argument('--duration', type=float, default=8.0, help='simulated time [s]')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='override a parameter (as isph-twin run --set)')
    args = ap.parse_args(argv)
    cfg = params.load_config(args.config)
    for item in args.set:
        name, value = parse_set(item)
        cfg[name] = value
    cfg = params.validate(cfg)
    case = cases.build('pipeline_scour', cfg)
    dx = case.model.dx
    z0 = case.bed.z_rough
    # the log law's mean over the approach sample's rows (the water from 0.3 dx to 2 dx)
    zz = np.linspace(0.3 * dx, 2.0 * dx, 200)
    law = case.speed * np.mean(np.log(zz / z0)) / (np.log(case.Hw / z0) - 1.0)
    t0 = time.perf_counter()
    rows, guarded, next_out = [], 0, 0.5
    while case.t < args.duration:
        case.step()
        guarded += case.model.bed_guarded
        rows.append(sample(case))
        if case.t >= next_out - 1e-9:
            m = np.nanmean(np.array(rows), axis=0)
            o = case.observe()
            print(f't {case.t:5.2f} s  dP {m[0]:6.1f} Pa  gap {m[1]:.3f}  approach {m[2]:.3f} '
                  f'(log law {law:.3f})  lee {m[3]:+.3f} m/s  bed guard {guarded}  '
                  f'S/D {o["S_over_D"]:.2f}  {case.bed.counts}  '
                  f'[{time.perf_counter() - t0:.0f} s]', flush=True)
            rows, guarded, next_out = [], 0, next_out + 0.5


if __name__ == '__main__':
    main()
