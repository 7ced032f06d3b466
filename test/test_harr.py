"""Seepage under a wall on permeable ground (issue 16, mechanism III) against the closed-form
solution (conformal mapping, as in Harr 1962, Groundwater and Seepage, ch. 5).

An impervious wall (weir) of base width b = 2c rests on a sand layer of depth T = 2c over an
impervious bottom; the water upstream stands at the head H2 + dH, downstream at H2
(constant-head reservoirs on the ground either side, :attr:`ISPH.reservoirs`); the layer runs
2T beyond the wall on either side to impervious ends (the flow there is e^(-2 pi) = 0.2 % of
the flow near the wall). dx = c/10. Steady state after 0.15 s (the Darcy time scale is
milliseconds), heads averaged over the next 0.15 s.

Closed form for the strip (infinite horizontal extent): t = exp(pi s / T) (s = x + i z) maps
the layer onto a half-plane, where the complex potential is a Schwarz-Christoffel integral,
dW/dt = i A / sqrt(t (t - alpha)(t - beta)), alpha = exp(-pi c / T), beta = exp(pi c / T),
A = dH / J, J = int_alpha^beta dtau / sqrt(tau (tau - alpha)(beta - tau)). The uplift head along
the base is h(x) = H2 + dH (1 - J(alpha, t(x)) / J) and the upward gradient anywhere
i = Im(dW/ds). For T -> infinity (J -> pi) these are Harr's h = H2 + (dH/pi) arccos(x/c) and
i_exit = dH / (pi sqrt(x^2 - c^2)) (checked here to 1 %).

Bands (measured in brackets): the uplift head along the base within 0.05 dH of the closed
form (worst 0.043 dH, one spacing from a corner), and within 0.15 dH in the column at each
corner (0.107 dH: the column next to the reservoir, where the closed form has its square-root
singularity); the uplift force per metre and its moment about the downstream toe within 2 %
(0.005 %, 1.0 %); the exit gradient downstream of the wall,
from the heads of the sand 1 and 3 sites below the surface (the piping criterion's stencil)
against the closed form at that depth, 2.5 to 20 spacings from the toe, within 10 % (5 %).
"""

import cmath
import math

import numpy as np
import pytest
from scipy import integrate

from isph_twin import params
from isph_twin.core import geometry as geo
from isph_twin.core import loads
from isph_twin.core import sph
from isph_twin.core.solver import ISPH
from isph_twin.core.solver import State
from isph_twin.params import model_config

C = 0.1                 # half the base width [m]
T = 0.2                 # depth of the sand layer [m]
L = 0.5                 # the layer runs from -L to L
DX = 0.01
H2, DH = 0.05, 0.05     # downstream head, head difference [m] (heads above the ground z = 0)


class Strip:
    """The closed-form seepage under a wall of half-width c on a layer of depth T."""

    def __init__(self, c, depth, dh, h2):
        self.c, self.T, self.dh, self.h2 = c, depth, dh, h2
        self.alpha = math.exp(-math.pi * c / depth)
        self.beta = math.exp(math.pi * c / depth)
        self.J = self._j(self.beta)

    def _j(self, t):
        a, b = self.alpha, self.beta
        return integrate.quad(lambda u: 1.0 / math.sqrt(u * (u - a) * (b - u)), a, t,
                              limit=200)[0]

    def uplift_head(self, x):
        """Head on the base at -c <= x <= c."""
        return self.h2 + self.dh * (1.0 - self._j(math.exp(math.pi * x / self.T)) / self.J)

    def gradient_up(self, x, z):
        """Upward hydraulic gradient -dh/dz at (x, z), z < 0 in the layer."""
        t = cmath.exp(math.pi * complex(x, z) / self.T)
        dw = (1j * self.dh / self.J * (math.pi / self.T) * t
              / (cmath.sqrt(t) * cmath.sqrt(t - self.alpha) * cmath.sqrt(t - self.beta)))
        return dw.imag            # dW/ds = dh/dx - i dh/dz


def test_closed_form_is_harrs_in_a_deep_layer():
    deep = Strip(C, 50 * C, DH, H2)
    for x in (-0.5 * C, 0.0, 0.5 * C):
        harr = H2 + DH / math.pi * math.acos(x / C)
        assert deep.uplift_head(x) == pytest.approx(harr, abs=0.01 * DH)
    for x in (1.25 * C, 2.0 * C, 4.0 * C):
        harr = DH / (math.pi * math.sqrt(x * x - C * C))
        assert deep.gradient_up(x, -1e-9) == pytest.approx(harr, rel=0.01)


@pytest.fixture(scope='module')
def weir():
    cfg = params.defaults()
    cfg.update({'solver.dx': DX})
    mcfg = model_config(params.validate(cfg))
    rho0 = mcfg.solver.rho0
    layers = geo.wall_layers(DX, mcfg.solver.h_factor * DX)
    top = 7 * DX
    walls, wn = geo.tank(-L, L, -T, top, DX, layers)
    wall, wall_n = geo.solid_box(-C, C, 0.0, top, DX, faces='b')
    feed = geo.block(-L, L, 0.0, 3 * DX, DX)
    feed = feed[np.abs(feed[:, 0]) > C]
    parts = [(geo.block(-L, L, -T, 0.0, DX), sph.SAND, None), (feed, sph.INLET, None),
             (walls, sph.WALL, wn), (wall, sph.WALL, wall_n)]
    pos = np.concatenate([p for p, _, _ in parts])
    kind = np.concatenate([np.full(p.shape[0], k, np.int8) for p, k, _ in parts])
    nrm = np.concatenate([np.zeros_like(p) if n is None else n for p, _, n in parts])
    st = State(pos, np.zeros_like(pos), kind, np.full(pos.shape[0], rho0 * DX * DX),
               normal=nrm)
    model = ISPH(st, mcfg, bounds=(-L - 0.1, L + 0.1, -T - 0.1, top + 0.1))
    model.no_surface.append((-1.0, 1.0, -1.0, 1.0))        # closed: no free surface
    model.reservoirs = [(-1.0, -C, -DX, 1.0, H2 + DH), (C, 1.0, -DX, 1.0, H2)]
    rg = rho0 * mcfg.solver.gravity
    nx, nz = int(round(2 * L / DX)), int(round(T / DX))
    heads = []
    while model.state.t < 0.3:
        model.step()
        if model.state.t > 0.15:
            s = model.state
            m = s.kind == sph.SAND
            ix = np.floor((s.pos[m, 0] + L) / DX).astype(int)
            iz = np.floor((s.pos[m, 1] + T) / DX).astype(int)
            grid = np.full((nx, nz), np.nan)
            grid[ix, iz] = s.p[m] / rg + s.pos[m, 1]
            heads.append(grid)
    base = loads.Face('base', (-C, 0.0), (C, 0.0), (0.0, -1.0), 'pore')
    (fx, fz), moment, _ = loads.structure_load(model, [base], about=(C, 0.0))
    x = -L + (np.arange(nx) + 0.5) * DX
    return x, np.mean(heads, axis=0), (fz, moment, rg), Strip(C, T, DH, H2)


def test_uplift_on_the_base(weir):
    x, h, (fz, moment, rg), ref = weir
    under = np.abs(x) < C
    assert under.sum() == 20
    for xk, hk in zip(x[under], h[under, -1]):          # the sand row under the base
        band = 0.15 if abs(xk) > C - DX else 0.05
        assert hk == pytest.approx(ref.uplift_head(xk), abs=band * DH), xk
    force = integrate.quad(lambda u: rg * ref.uplift_head(u), -C, C, limit=200)[0]
    mom = integrate.quad(lambda u: rg * ref.uplift_head(u) * (C - u), -C, C, limit=200)[0]
    assert fz == pytest.approx(force, rel=0.02)
    assert moment == pytest.approx(mom, rel=0.02)


def test_exit_gradient_downstream_of_the_wall(weir):
    x, h, _, ref = weir
    for k_off in (2, 4, 9, 19):
        k = int(np.argmin(np.abs(x - (C + (k_off + 0.5) * DX))))
        model = (h[k, -4] - h[k, -2]) / (2 * DX)          # sites 1 and 3 below the surface
        assert model == pytest.approx(ref.gradient_up(x[k], -2.5 * DX), rel=0.10), x[k]
