"""The sub-particle-scale (Smagorinsky) eddy viscosity, ``solver.sps_cs`` (Gotoh, Shibahara &
Sakai 2001; Shao & Gotoh 2005): nu_t = (C_s dx)^2 |S|.

- The strain rate is exact for a linear shear, at a free edge of the water too: on a jittered
  lattice sheared as u = gamma z, (nu + nu_t)/nu = 1 + (C_s dx)^2 gamma / nu to 1e-9; the
  particles that the PPE makes free-surface rows (n < 0.95 n0) keep nu.
- Steady plane Poiseuille flow with the closure against the mixing-length solution of
  d/dz[(nu + l^2 |u'|) u'] = -F, l = C_s dx (integrated here to 1e-6): gap 1 mm, L/dx = 20,
  C_s = 0.5, F = 3.2 m/s^2 (laminar centre-line speed 0.40 m/s, Re = 400, so that nu_t reaches
  0.6 nu at the walls); after 0.5 s (five laminar start-up times) the centre-line speed is
  within 8 % of the closure's 0.278 m/s and the profile's RMS error within 6 % of it, where the
  laminar solution is 44 % faster. Measured: 6.1 % and 4.9 %; the laminar run of the same
  operator is 5.4 % fast against its own exact solution at this resolution (the viscous
  operator's known lattice error, see the Taylor-Green test), so the closure adds about 1 %.
- C_s = 0 leaves every result bit for bit as it was (the eddy-viscosity pass is not run).
"""

import numpy as np
import pytest

from isph_twin import cases
from isph_twin import params
from isph_twin.core import geometry as geo
from isph_twin.core import kernel
from isph_twin.core import neighbours
from isph_twin.core import sph
from isph_twin.core.kernel import SUPPORT


def _mixing_length_poiseuille(z, force, nu, l2, gap):
    """Steady channel flow u(z) between no-slip plates at z = 0 and gap with the eddy viscosity
    l2 |du/dz|: the shear stress is force (gap/2 - z), so l2 u'^2 + nu u' = force (gap/2 - z)."""
    zz = np.linspace(0.0, gap / 2, 200001)
    tau = force * (gap / 2 - zz)
    du = tau / nu if l2 == 0.0 else (-nu + np.sqrt(nu * nu + 4.0 * l2 * tau)) / (2.0 * l2)
    u = np.concatenate([[0.0], np.cumsum(0.5 * (du[1:] + du[:-1]) * np.diff(zz))])
    return np.interp(np.minimum(z, gap - z), zz, u)


def test_strain_rate_of_a_linear_shear_is_exact_at_a_free_edge_too():
    dx, rho0, nu, cs, gamma = 0.01, 1000.0, 1e-6, 0.2, 3.0
    h = 1.3 * dx
    pos = geo.block(0.0, 0.2, 0.0, 0.1, dx)
    rng = np.random.default_rng(3)
    pos = pos + rng.uniform(-0.1, 0.1, pos.shape) * dx
    n = pos.shape[0]
    vel = np.column_stack([gamma * pos[:, 1], np.zeros(n)])
    kind = np.full(n, sph.FLUID, np.int8)
    mass = np.full(n, rho0 * dx * dx)
    start, nbr, _ = neighbours.neighbour_list(pos, SUPPORT * h, 0.0)
    visc = np.zeros(n)
    sph.eddy_viscosity(pos, vel, kind, mass, start, nbr, h, 0.0, rho0, (cs * dx) ** 2, nu, 0.0,
                       visc)
    np.testing.assert_allclose(visc, 1.0 + (cs * dx) ** 2 * gamma / nu, rtol=1e-9)
    # with the free-surface test of the PPE (n < 0.95 n0) the edge rows keep the molecular value
    nd, lam = np.zeros(n), 0.95 * kernel.lattice_number_density(dx, h)
    sph.density_pass(pos, vel, kind, mass, np.zeros((n, 2)), start, nbr, h, dx, 0.0, rho0, 1e-4,
                     True, np.zeros(n), nd, np.zeros(n, np.int64), np.zeros((n, 2)),
                     np.zeros((n, 4)), np.zeros((n, 4)))
    sph.eddy_viscosity(pos, vel, kind, mass, start, nbr, h, 0.0, rho0, (cs * dx) ** 2, nu, lam,
                       visc)
    edge = nd < lam
    assert 0 < edge.sum() < n
    np.testing.assert_allclose(visc[edge], 1.0)
    np.testing.assert_allclose(visc[~edge], 1.0 + (cs * dx) ** 2 * gamma / nu, rtol=1e-9)
    # a rotation has no strain
    vel = np.column_stack([-pos[:, 1], pos[:, 0]])
    sph.eddy_viscosity(pos, vel, kind, mass, start, nbr, h, 0.0, rho0, (cs * dx) ** 2, nu, 0.0,
                       visc)
    np.testing.assert_allclose(visc, 1.0, atol=1e-9)


def test_steady_poiseuille_flow_with_the_closure_matches_the_mixing_length_solution():
    gap, nu, force, cs = 1e-3, 1e-6, 3.2, 0.5
    dx = gap / 20
    cfg = params.defaults()
    cfg.update({'case': 'poiseuille', 'solver.dx': dx, 'solver.gravity': 0.0,
                'solver.body_force_x': force, 'solver.nu': nu, 'solver.sps_cs': cs,
                'solver.clamp_negative_pressure': False, 'poiseuille.gap': gap,
                'poiseuille.length': 0.4e-3})
    case = cases.build('poiseuille', params.validate(cfg))
    m, s = case.model, case.state
    while s.t < 0.5:
        m.step()
    f = s.kind == sph.FLUID
    u_ref = _mixing_length_poiseuille(s.pos[f, 1], force, nu, (cs * dx) ** 2, gap)
    u_lam = _mixing_length_poiseuille(s.pos[f, 1], force, nu, 0.0, gap)
    assert u_lam.max() > 1.4 * u_ref.max()
    assert s.vel[f, 0].max() == pytest.approx(u_ref.max(), rel=0.08)
    assert np.sqrt(np.mean((s.vel[f, 0] - u_ref) ** 2)) < 0.06 * u_ref.max()
    # the flow stays along the channel (measured 1.2 %; the laminar run at this Re: 3 %)
    assert np.abs(s.vel[f, 1]).max() < 0.03 * u_ref.max()
    assert m.visc.max() > 1.5                    # the closure is active near the walls


def test_the_closure_needs_a_viscosity():
    cfg = params.defaults()
    cfg.update({'case': 'hydrostatic', 'solver.nu': 0.0, 'solver.sps_cs': 0.1})
    with pytest.raises(ValueError, match='sps_cs'):
        cases.build('hydrostatic', params.validate(cfg))
