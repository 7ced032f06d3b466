"""How far does the vertical jet's pressure near the bed stray from hydrostatic, step by step?

    .venv/bin/python scripts/jet_pressure_excess.py --start 4.0 --steps 400

Runs the twin of ``--config`` (default config/vertical_jet.yaml) to ``--start`` seconds, then
on each of ``--steps`` steps takes the excess of the water's pressure over the hydrostatic one
below the level (the level: the 99.5th percentile of the water's height away from the jet,
|x| > 0.5 m, plus dx/2), over the water within ``--band`` metres of the bed, and prints the
median over steps of its median, the range of that median, and the steps whose median is off
by more than ``--flag`` pascals. A pool whose pressure collapses with every nozzle row (the
fault fixed in the sixth session of 2026-12-22) shows a range of a whole hydrostatic head.
"""

import argparse

import numpy as np

import isph_twin  # noqa: F401  (thread-runtime defaults before numpy is imported)
from isph_twin import params
from isph_twin.core import sph
from isph_twin.twin.twin import Twin


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--config', default='config/vertical_jet.yaml')
    ap.add_argument('--start', type=float, default=4.0, help='sampling starts here [s]')
    ap.add_argument('--steps', type=int, default=400, help='steps sampled')
    ap.add_argument('--band', type=float, default=0.3, help='height above the bed [m]')
    ap.add_argument('--flag', type=float, default=500.0, help='report steps beyond this [Pa]')
    a = ap.parse_args(argv)
    twin = Twin(params.load_config(a.config))
    while twin.t < a.start:
        twin.step()
    model = twin.case.model
    g = abs(model.gz)
    medians, flagged = [], 0
    for _ in range(a.steps):
        twin.step()
        st = model.state
        water = st.kind == sph.FLUID
        x, z, p = st.pos[water, 0], st.pos[water, 1], st.p[water]
        level = np.percentile(z[np.abs(x) > 0.5], 99.5) + 0.5 * model.dx
        near = (z > 0.0) & (z < a.band)
        med = float(np.median(p[near] - model.rho0 * g * (level - z[near])))
        medians.append(med)
        if abs(med) > a.flag:
            flagged += 1
    m = np.array(medians)
    print(f't = {a.start:.3f}-{twin.t:.3f} s, {a.steps} steps: near-bed pressure excess over '
          f'hydrostatic, median of the step medians {np.median(m):.0f} Pa, range '
          f'{m.min():.0f} ... {m.max():.0f} Pa; {flagged} steps beyond +-{a.flag:.0f} Pa')


if __name__ == '__main__':
    main()
