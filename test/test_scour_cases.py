"""The scour cases, run at reduced size: the seed's spacing of 1 cm and a 0.1 m jet at
h/B = 5, in a 0.8 m tank over a thin bed, for 3 s (the full case is
config/vertical_jet.yaml, 15 s). To get a hole several grains deep in that time the jet runs
at 1.5 m/s instead of 0.74 m/s; the physics (critical velocity, van Rijn pick-up, settling,
avalanching) is the default one.

Vertical jet (Akashi & Saito 1980 set-up):
- sand is conserved (grains in the bed + suspended + exported = initial, exactly; the issue
  asks for 0.1 %);
- the hole is under the jet: its deepest point within 2 B of the axis (early on, the deepest
  points are the two troughs under the wall jets either side of the stagnation point);
- it has ridges beside it: bed above its initial level at some |x| > B/2;
- the profile is symmetric about the axis: the hole's centroid lies within B/2 of the axis,
  the volumes eroded left and right of it agree within 50 % of their mean (measured
  0.22 vs 0.14 grain-columns x m after the tank's weirs got faces on both sides, issue 12:
  the hole is one or two grains deep at 3 s, so one grain more or less on a side is 10 %),
  and there are
  ridges on both sides (the flow is unsteady and the particles are not mirror images, and the
  hole is a few grains deep, so a point-by-point mirror comparison is all grain noise);
- the maximum depth does not decrease in time by more than one grain (avalanching can refill
  a grain-sized notch).
Below threshold: the 0.74 m/s jet over a bed of 2 cm gravel (u_bc = 1.2 m/s > u0), 3 s: the
velocity next to the bed exceeds the seed sand's u_bc (0.14 m/s: the jet does reach the bed and
would move sand; measured 0.32 m/s by 3 s, 0.09 m/s by 2.2 s: the starting jet's front, 5 B
below the nozzle, passes 0.14 m/s next to the bed at 2.48 s), never exceeds the gravel's, and
not one grain moves. The pool's pressure 0.3 m either side of the axis, 0.1 m above the bed,
against hydrostatic below the pool level, over the steps from 1 s: median within 0.05 rho g H,
99th percentile within 0.15 rho g H, largest within 0.4 rho g H. The bounds come from the
spread of seven runs whose water started 1e-9 m apart (2026-12-24; last bits decide which
steps pulse): medians 106-158 Pa (0.015-0.023 rho g H), 99th percentiles 499-790 Pa (at most
0.115), largest 817-2,007 Pa (at most 0.29; the unperturbed run's 817 Pa is the smallest of the
seven, so a bound on every step at 0.15 rho g H, this test's before, held by luck). Before the
inlet's feed rows lost the static cap's Neumann jump and the bed's top row got the surface
ramp, the pool's pressure fell by 6.7 kPa every 13 steps (median +1.9 kPa), with a nozzle row,
and by 2-4.6 kPa whenever a bed corner's top row was flagged a free surface: each of the three
bounds fails on that.
Seawall: the lab-scale overflow (config/seawall_overflow.yaml) runs through the nappe's impact
and scours the landward ground next to the wall, conserving sand; below the crest it idles
(no compute, state unchanged).
"""

import os

import numpy as np
import pytest

from isph_twin import params
from isph_twin.cases import build
from isph_twin.core import sph
from isph_twin.core.scour import critical_velocity

B = 0.1


def _jet_cfg(**over):
    cfg = params.defaults()
    cfg.update({'case': 'vertical_jet', 'solver.dx': 0.01, 'solver.dt': 0.001,
                'vertical_jet.nozzle_width': B, 'vertical_jet.tank_width': 0.8,
                'vertical_jet.bed_depth': 0.08, 'vertical_jet.water_depth': 0.7,
                'vertical_jet.ramp_time': 0.3})
    cfg.update(over)
    return params.validate(cfg)


def _run(case, t_end, every=0.1):
    series = []
    next_t = 0.0
    while case.t < t_end:
        case.step()
        if case.t >= next_t:
            series.append((case.t, case.bed.scour()['max_depth']))
            next_t += every
    return series


@pytest.fixture(scope='module')
def jet():
    case = build('vertical_jet', _jet_cfg(**{'vertical_jet.velocity': 1.5}))
    series = _run(case, 3.0)
    return case, series


def test_jet_conserves_sand(jet):
    case, _ = jet
    bed = case.bed
    assert bed.n_total() == bed.n_initial
    assert bed.counts['detached'] > 0


def test_jet_digs_a_hole_under_the_jet_with_ridges(jet):
    case, _ = jet
    x, zb, zb0 = case.bed.profile()
    depth = zb0 - zb
    dx = case.bed.dx
    k = int(np.argmax(depth))
    assert depth[k] >= 2 * dx, depth
    assert abs(x[k]) <= 2 * B, (x[k], depth)
    ridge = (np.abs(x) > B / 2) & (depth < -0.5 * dx)
    assert ridge.any(), depth


def test_jet_profile_is_symmetric(jet):
    case, _ = jet
    x, zb, zb0 = case.bed.profile()
    depth = zb0 - zb
    assert np.allclose(x, -x[::-1])               # columns symmetric about the axis
    hole = np.maximum(depth, 0.0)
    left, right = hole[x < 0].sum(), hole[x > 0].sum()
    assert abs(left - right) <= 0.5 * 0.5 * (left + right), (left, right, depth)
    centroid = float((x * hole).sum() / hole.sum())
    assert abs(centroid) < B / 2, centroid
    ridge = depth < -0.5 * case.bed.dx
    assert ridge[x < 0].any() and ridge[x > 0].any(), depth


def test_jet_depth_grows_monotonically(jet):
    _, series = jet
    d = np.array([s[1] for s in series])
    assert d[-1] > 0
    running_max = np.maximum.accumulate(d)
    assert np.all(running_max - d <= 0.01 + 1e-12), d


def test_a_void_in_the_jets_supply_pipe_is_seen(jet):
    """The jet's supply pipe is closed water (a ``no_surface`` box): the 3-s jet opened no
    void there, and a hole of 2 spacings' radius cut out of its water is counted in the
    step that follows and in the next steps in which the inlet adds particles (the count is
    taken from the step's density pass, which those additions do not hide); the case
    carries the limit."""
    case, _ = jet
    m, st = case.model, case.state
    assert m.no_surface and m.void_particles() == 0
    assert case.observe()['void_particles'] == 0.0
    assert any(lim.key == 'void_particles' for lim in case.limits)
    x0, x1, z0, z1 = m.no_surface[0]
    centre = np.array([0.5 * (x0 + x1), 0.5 * (z0 + z1)])
    hole = (st.kind == sph.FLUID) & (np.hypot(*(st.pos - centre).T) < 2.0 * case.bed.dx)
    assert hole.sum() >= 5
    m.remove_particles(hole)
    seen, grown = [], []
    for _ in range(30):
        n = case.state.n
        case.step()
        seen.append(m.void_particles())
        if case.state.n > n:
            grown.append(seen[-1])
    assert seen[0] >= 4, seen
    assert grown and grown[0] >= 4, (grown, seen)
    assert case.observe()['void_particles'] == seen[-1]


def test_jet_below_threshold_moves_nothing():
    gravel = {'sand.grain_diameter': 0.02, 'sand.grain_density': 2650.0}
    cfg = _jet_cfg(**gravel)
    u_bc = critical_velocity(0.0, d=0.02, rho_sp=2650.0)
    assert u_bc > 1.1 * cfg['vertical_jet.velocity']
    case = build('vertical_jet', cfg)
    rho_g = cfg['solver.rho0'] * 9.81
    far = []
    while case.t < 3.0:
        case.step()
        if case.t >= 1.0:
            # the pool's pressure away from the jet, against hydrostatic below the pool level
            far += [case.pool_pressure_excess(xc, 0.1) for xc in (-0.3, 0.3)]
    far = np.abs(far)
    rho_g_h = rho_g * case.info['water_depth']
    stats = (np.median(far), np.percentile(far, 99), far.max())
    assert stats[0] <= 0.05 * rho_g_h, stats
    assert stats[1] <= 0.15 * rho_g_h, stats
    assert stats[2] <= 0.4 * rho_g_h, stats
    bed = case.bed
    # the jet did reach the bed: the velocity next to it exceeded what moves the seed's sand
    assert bed.max_ratio * u_bc > critical_velocity(0.0), bed.max_ratio
    assert bed.max_ratio < 1.0
    assert bed.counts == {'detached': 0, 'deposited': 0, 'fallen': 0, 'avalanched': 0}
    x, zb, zb0 = bed.profile()
    assert np.array_equal(zb, zb0)


def test_seawall_overflow_scours_the_landward_toe():
    cfg = params.load_config(os.path.join(os.path.dirname(__file__), '..', 'config',
                                          'seawall_overflow.yaml'))
    case = build('seawall_overflow', cfg)
    _run(case, 1.2)
    bed = case.bed
    sc = bed.scour()
    assert sc['max_depth'] >= 0.99 * bed.dx
    assert 0.0 < sc['x_at_max'] < 0.4                 # at the toe, where the nappe lands
    assert bed.n_total() == bed.n_initial
    assert np.isfinite(case.state.vel).all()


def test_seawall_idles_below_the_crest():
    cfg = params.defaults()
    cfg.update({'case': 'seawall_overflow', 'seawall.water_level': 0.1})
    case = build('seawall_overflow', params.validate(cfg))
    pos = case.state.pos.copy()
    for _ in range(50):
        r = case.step()
        assert r.idle
    assert case.t == pytest.approx(50 * cfg['idle_interval'])
    assert np.array_equal(case.state.pos, pos)
