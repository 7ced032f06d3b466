"""Terzaghi's quick-sand test (issue 16, mechanism III): a sand column in a tube under an upward
head difference raised in steps. Grains must stay while the upward gradient is below the
critical one, i_c = (rho_sp/rho0 - 1)(1 - eps) = 0.36 for the seed sand (1600 kg/m^3,
porosity 0.4), and lift (heave, the quick condition) above it.

The tube (10 columns, dx = 5 mm) holds, from the bottom: a constant-head reservoir (3 rows of
feed particles whose PPE rows are at the hydrostatic pressure of the head H,
:attr:`isph_twin.core.solver.ISPH.reservoirs`), 16 rows of bed sand and 6 rows of water with a
free surface at z_w. The head difference H - z_w = f i_c L_s across the sand (L_s = 16 dx) is
raised in steps f = 0, 0.6, ..., 1.1, each held 0.4 s (4 averaging times of the piping
criterion). Measured over the second half of each step: the head gradient in the sand (a
straight-line fit of P/(rho0 g) + z over the sand away from its ends), the Darcy velocity (the
sand's mean vertical velocity away from the tube walls: the column next to each no-slip wall
runs at 0.77 of the others) and the model's exit gradient output
(:attr:`SandBed.last_exit_gradient`).

- Steady 1-D seepage against Darcy-Forchheimer (Ergun 1952 coefficients): at every step below
  the onset the Darcy velocity is the law's for the measured gradient within 5 % (measured:
  2.5 % low), and the exit gradient output is the measured gradient within 10 % (measured:
  -5 % to +0.4 %).
- The onset: no grain lifts while the measured gradient is below 0.9 i_c; grains lift by the
  last step; the gradient of the first step with a lifted grain is within 10 % of i_c
  (measured: none up to 0.92 i_c, the first at 0.97 i_c).
"""

import math

import numpy as np
import pytest

from isph_twin import params
from isph_twin.core import geometry as geo
from isph_twin.core import sph
from isph_twin.core.sand import SandBed
from isph_twin.core.solver import ISPH
from isph_twin.core.solver import State
from isph_twin.params import model_config

DX = 0.005
NCOL, NSAND, NWATER, NFEED = 10, 16, 6, 3
STEPS = (0.0, 0.6, 0.8, 0.85, 0.9, 0.95, 1.0, 1.05, 1.1)
HOLD = 0.4


def _column():
    cfg = params.defaults()
    cfg.update({'solver.dx': DX})
    cfg = params.validate(cfg)
    mcfg = model_config(cfg)
    rho0 = cfg['solver.rho0']
    layers = geo.wall_layers(DX, cfg['solver.h_factor'] * DX)
    w = NCOL * DX
    z_sand = NFEED * DX
    z_top = z_sand + (NSAND + NWATER) * DX
    walls, normals = geo.tank(0.0, w, 0.0, z_top + 10 * DX, DX, layers)
    parts = [(geo.block(0.0, w, z_sand + NSAND * DX, z_top, DX), sph.FLUID, None),
             (geo.block(0.0, w, z_sand, z_sand + NSAND * DX, DX), sph.SAND, None),
             (geo.block(0.0, w, 0.0, z_sand, DX), sph.INLET, None),
             (walls, sph.WALL, normals)]
    pos = np.concatenate([p for p, _, _ in parts])
    kind = np.concatenate([np.full(p.shape[0], k, np.int8) for p, k, _ in parts])
    nrm = np.concatenate([np.zeros_like(p) if n is None else n for p, _, n in parts])
    st = State(pos, np.zeros_like(pos), kind, np.full(pos.shape[0], rho0 * DX * DX),
               normal=nrm)
    model = ISPH(st, mcfg, bounds=(-0.1, w + 0.1, -0.1, z_top + 0.2))
    # the reservoir under the sand is closed: no free surface there
    model.no_surface.append((-1.0, w + 1.0, -1.0, z_sand + DX))
    bed = SandBed(model, mcfg, 0.0, z_sand, NCOL, NSAND + NWATER)
    nu, eps, d = cfg['solver.nu'], cfg['sand.porosity'], cfg['sand.grain_diameter']
    a = cfg['porous.ergun_a'] * nu * (1 - eps) ** 2 / (eps ** 3 * d ** 2)
    b = cfg['porous.ergun_b'] * (1 - eps) / (eps ** 3 * d)
    return model, bed, z_sand, z_top, (a, b, cfg['solver.gravity'])


def _darcy(i, a, b, g):
    """The Darcy velocity of the Darcy-Forchheimer law i g = (a + b v) v."""
    return (-a + math.sqrt(a * a + 4.0 * b * i * g)) / (2.0 * b)


@pytest.fixture(scope='module')
def column():
    model, bed, z_sand, z_top, law = _column()
    rg = model.rho0 * abs(model.gz)
    ic = bed.i_crit
    out = []
    for f in STEPS:
        head = z_top + f * ic * NSAND * DX
        model.reservoirs = [(-1.0, 1.0, -1.0, z_sand, head)]
        t_end = model.state.t + HOLD
        grad, vel, exit_ = [], [], []
        piped = bed.piped
        while model.state.t < t_end:
            info = model.step()
            bed.update(info.dt)
            if model.state.t > t_end - 0.5 * HOLD:
                st = model.state
                s = st.kind == sph.SAND
                z = st.pos[s, 1]
                core = (z > z_sand + 2 * DX) & (z < z_sand + (NSAND - 2) * DX)
                grad.append(-np.polyfit(z[core], st.p[s][core] / rg + z[core], 1)[0])
                x = st.pos[s, 0]
                inner = core & (x > DX) & (x < (NCOL - 1) * DX)
                vel.append(float(st.vel[s, 1][inner].mean()))
                exit_.append(bed.last_exit_gradient)
        out.append({'f': f, 'i': float(np.mean(grad)), 'v': float(np.mean(vel)),
                    'exit': float(np.mean(exit_)), 'lifted': bed.piped - piped})
    return out, ic, law


def test_upward_seepage_obeys_darcy_forchheimer_and_the_exit_gradient_output(column):
    steps, ic, (a, b, g) = column
    assert steps[0]['lifted'] == 0 and abs(steps[0]['i']) < 0.01 * ic     # still water
    below = [s for s in steps[1:] if s['i'] < 0.9 * ic and s['lifted'] == 0]
    assert len(below) >= 3, steps
    for s in below:
        assert s['v'] == pytest.approx(_darcy(s['i'], a, b, g), rel=0.05), s
        assert s['exit'] == pytest.approx(s['i'], rel=0.10), s


def test_the_bed_heaves_at_the_critical_gradient(column):
    steps, ic, _ = column
    first = next((s for s in steps if s['lifted']), None)
    assert first is not None, steps              # it lifts above i_c
    for s in steps:
        if s['i'] < 0.9 * ic:                    # and stays below it
            assert s['lifted'] == 0, (s, steps)
    assert first['i'] == pytest.approx(ic, rel=0.10), (first, steps)
    assert steps[-1]['lifted'] > 0, steps        # above it the column goes on heaving
