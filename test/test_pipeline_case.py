"""The pipeline scour case (Mao 1986; config/pipeline_scour.yaml) at a coarse spacing
(D/dx = 5, 1.5 s): its geometry (the pipe rests on the bed, no water inside it, the sites it
covers are kept free of sand), the periodic channel's drive holding the mean current at its
target, no wall crossing, exact sand conservation, its input checks, the profiles written at
the comparison times and the comparison with Mao's measured S/D(t)."""

import os

import numpy as np
import pytest

from isph_twin import params
from isph_twin.cases import build
from isph_twin.cases import validation_data
from isph_twin.core import sph
from isph_twin.offline import runner

CONFIG = os.path.join(os.path.dirname(__file__), '..', 'config', 'pipeline_scour.yaml')


def _cfg(**over):
    cfg = params.load_config(CONFIG)
    cfg.update({'solver.dx': 0.01, 'solver.dt_max': 0.002, 'pipeline.length': 0.6,
                'pipeline.sand_upstream': 0.2, 'pipeline.sand_downstream': 0.3,
                'pipeline.bed_depth': 0.05, 'pipeline.ramp_time': 0.5})
    cfg.update(over)
    return params.validate(cfg)


@pytest.fixture(scope='module')
def case():
    return build('pipeline_scour', _cfg())


def test_geometry(case):
    st = case.state
    D, dx = case.D, case.info['dx']
    r = np.hypot(st.pos[:, 0], st.pos[:, 1] - D / 2)
    water = st.kind == sph.FLUID
    pipe = (st.kind == sph.WALL) & (r < D / 2)
    assert pipe.sum() == pytest.approx(np.pi * D * D / 4 / dx ** 2, rel=0.15)
    assert r[pipe].max() == pytest.approx(D / 2 - dx / 2, rel=1e-9)
    assert st.pos[pipe, 1].min() > 0.0                 # resting on the bed, not in it
    assert r[water].min() >= D / 2 + 0.25 * dx - 1e-12
    assert st.pos[water, 1].min() > 0.0 and st.pos[water, 1].max() < case.Hw
    # normals of the pipe point from the water into it
    n = st.normal[pipe]
    radial = (st.pos[pipe] - [0.0, D / 2]) / np.maximum(r[pipe, None], 1e-12)
    ring = r[pipe] > 0.25 * dx
    assert np.allclose(np.sum(n[ring] * radial[ring], axis=1), -1.0)
    bed = case.bed
    assert bed.blocked.any()
    c = bed.centre(*np.nonzero(bed.blocked))
    assert np.all(np.hypot(c[:, 0], c[:, 1] - D / 2) < D / 2 + dx / 2)
    assert np.all(c[:, 1] > 0.0)
    # the approach flow is held over the fixed bed across the seam, from the sand's
    # downstream end round to its upstream end
    ap, info = case.approach, case.info
    assert ap.x0 == pytest.approx(info['sand_to'])
    assert ap.length == pytest.approx(info['length'] - (info['sand_to'] - info['sand_from']))
    assert ap.depth == pytest.approx(case.Hw)
    assert build('pipeline_scour', _cfg(**{'pipeline.approach': 'none'})).approach is None


def _bed_head_drop(case):
    """Mean head P/(rho0 g) + z [m] of the water just above the bed minus that of the bed's
    bottom row of sand, away from the pipe (|x| > 2 D)."""
    m = case.model
    st = m.state
    dx = case.info['dx']
    head = st.p / (m.rho0 * abs(m.gz)) + st.pos[:, 1]
    far = np.abs(st.pos[:, 0]) > 2 * case.D
    sand = far & (st.kind == sph.SAND)
    bottom = sand & (st.pos[:, 1] < st.pos[sand, 1].min() + 0.5 * dx)
    water = far & (st.kind == sph.FLUID) & (st.pos[:, 1] < 2 * dx)
    return head[water].mean() - head[bottom].mean()


def test_current_is_held_and_walls_hold():
    """... and the bed's pore water stays hydrostatic: the bed is closed at its bottom and at
    rest, so away from the pipe its head equals the head of the water over it. Measured (3 s,
    every 0.5 s): within 0.25 cm; before the closed channel's PPE took its compatibility
    correction out of the water rows only, the bottom's head fell 0.9-1.6 cm below (a uniform
    sink in the pore water that grows over the run). Bound 0.5 cm (50 Pa, half a spacing of
    hydrostatic head)."""
    case = build('pipeline_scour', _cfg())
    crossed = surface = voids = 0
    drops = []
    while case.t < 3.0:
        r = case.step()
        crossed += r.crossed
        surface = max(surface, r.n_surface)
        voids = max(voids, case.model.void_particles())
        if case.t >= 0.5 * (len(drops) + 1):
            drops.append(_bed_head_drop(case))
    assert len(drops) == 6
    assert np.abs(drops).max() < 0.005, drops
    obs = case.observe()
    assert obs['mean_velocity'] == pytest.approx(0.35, rel=0.02)
    assert obs['max_speed'] > 0.35                     # the flow speeds up over the pipe
    assert crossed == 0
    assert surface == 0                                # a closed channel has no free surface
    assert voids == 0                                  # ... and no cavity
    assert case.bed.n_total() == case.bed.n_initial
    occ, _ = case.bed._grid()
    assert not (occ & case.bed.blocked).any()
    assert np.isfinite(case.state.vel).all()


def test_a_void_in_the_closed_channel_is_seen():
    """Water particles bordering a cavity in the closed channel are counted (observe()'s
    ``void_particles``, checked by the case's limits): none in the channel as built, the ring
    round a hole of 2 spacings' radius cut out of the water at mid-depth once it is."""
    case = build('pipeline_scour', _cfg())
    case.step()
    assert case.model.void_particles() == 0
    assert case.observe()['void_particles'] == 0.0
    st, dx = case.state, case.info['dx']
    centre = np.array([-2.0 * case.D, 0.5 * case.Hw])
    hole = (st.kind == sph.FLUID) & (np.hypot(*(st.pos - centre).T) < 2.0 * dx)
    assert hole.sum() >= 5
    case.model.remove_particles(hole)
    case.step()
    ring = np.hypot(*(case.state.pos - centre).T) < 3.1 * dx
    n = case.model.void_particles()
    assert 4 <= n <= np.count_nonzero(ring & (case.state.kind == sph.FLUID))
    assert case.observe()['void_particles'] == n
    assert any(lim.key == 'void_particles' for lim in case.limits)


def test_input_checks(case):
    case.check_input('inflow', (0.3, 0.0, 0.0))
    for bad in ((-0.1, 0.0, 0.0), (0.3, 0.0, 0.1), (float('nan'), 0.0, 0.0), (11.0, 0.0, 0.0)):
        with pytest.raises(ValueError):
            case.check_input('inflow', bad)
    with pytest.raises(ValueError, match='current'):
        case.check_input('water_level', (0.2,))


def test_profiles_at_the_comparison_times_and_the_validation_block(tmp_path, monkeypatch):
    from isph_twin.cases.scour import PipelineScour
    monkeypatch.setattr(PipelineScour, 'profile_times', (0.1, 0.2))
    cfg = _cfg(**{'output_interval': 0.05})
    s = runner.run_case(cfg, out_dir=str(tmp_path), duration=0.25, progress=False)
    assert s['status'] == 'ok', s['message']
    for t in ('0.1', '0.2'):
        rows = (tmp_path / f'profile_{t}s.csv').read_text().splitlines()
        assert rows[0] == 'x,zb0,zb,scour_depth' and len(rows) == 1 + 50
    assert (tmp_path / 'scour_vs_mao1986.png').stat().st_size > 10_000
    assert s['validation']['points'] == 0               # the run ends before t = 5 s
    assert s['scour']['bottom_reached'] is False


def test_s_is_the_scour_below_the_pipe_not_at_the_ends_of_the_bed(case):
    """S/D is the deepest point within -2 D .. 4 D of the pipe: a hole dug at the upstream
    end of the bed (where it meets the fixed bed) is max_depth, not S."""
    st, bed = case.state, case.bed
    saved = st.kind.copy()
    x = st.pos[:, 0]
    top = (st.kind == sph.SAND) & (st.pos[:, 1] > -bed.dx)
    st.kind[top & (x < bed.x0 + 3 * bed.dx)] = sph.FLUID           # 1 grain at the end
    st.kind[top & (np.abs(x - 0.065) < 0.5 * bed.dx)] = sph.FLUID  # 1 grain at 1.3 D
    obs = case.observe()
    assert obs['max_depth'] == pytest.approx(bed.dx)
    assert obs['S_over_D'] == pytest.approx(bed.dx / case.D)
    assert obs['x_at_S'] == pytest.approx(0.065)
    st.kind[:] = saved


def test_comparison_with_mao():
    tm, sm = validation_data.load('mao1986')
    order = np.argsort(tm)                  # two digitized points are out of time order
    t = np.unique(np.concatenate([np.linspace(0.0, 30.0, 121), tm[tm <= 30.0]]))
    exact = [{'t': v, 'S_over_D': float(np.interp(v, tm[order], sm[order]))} for v in t]
    c = runner.pipeline_comparison(exact)
    assert c['points'] == int(np.count_nonzero((tm >= 5.0) & (tm <= 30.0)))
    assert c['within_band'] and abs(c['worst_relative_error']) < 1e-9
    high = [dict(r, S_over_D=1.3 * r['S_over_D']) for r in exact]
    c = runner.pipeline_comparison(high)
    assert not c['within_band'] and c['worst_relative_error'] == pytest.approx(0.3, rel=0.05)
    assert 'plateau' not in c                           # 30 s does not reach it


def test_onset_velocity_is_sumers():
    """Sumer et al. (2001), currents: U_cr^2 / (g D (1 - n)(s - 1)) = 0.025 exp(9 e/D). Mao's
    pipe resting on his sand: 0.110 m/s, a third of his current; buried a tenth of D deeper,
    exp(0.45) times the U_cr^2; a gap under the pipe counts as resting."""
    from isph_twin.core.scour import pipeline_onset_velocity as onset
    u0 = onset(0.05, 0.0, 0.4, 2650.0)
    assert u0 == pytest.approx(np.sqrt(0.025 * 9.81 * 0.05 * 0.6 * 1.65), rel=1e-12)
    assert u0 == pytest.approx(0.110, abs=5e-4)
    assert (onset(0.05, 0.005, 0.4, 2650.0) / u0) ** 2 == pytest.approx(np.exp(0.9), rel=1e-12)
    assert onset(0.05, -0.01, 0.4, 2650.0) == u0
    for bad in ((0.0, 0.0, 0.4, 2650.0), (0.05, 0.0, 1.0, 2650.0), (0.05, 0.0, 0.4, 900.0)):
        with pytest.raises(ValueError):
            onset(*bad)


def _run_until(case, t_end):
    while case.t < t_end:
        case.step()


def test_onset_opens_a_tunnel_when_the_current_passes_sumers_velocity():
    """The current ramps to 0.35 m/s over 0.5 s: its mean passes U_cr = 0.110 m/s at about
    0.16 s, and then (not before) the sand within 3 spacings of the pipe's underside is piped
    away into the stream 3 D downstream; sand is conserved and the hole under the pipe is
    S = 3 dx at least. The state protocol carries the onset (a resumed run does not open a
    second tunnel)."""
    case = build('pipeline_scour', _cfg())
    dx, D = case.info['dx'], case.D
    assert case.embedment() == pytest.approx(0.0, abs=1e-12)
    assert case.onset_velocity() == pytest.approx(0.110, abs=5e-4)
    while case.onset_time is None:
        assert case.observe()['scour_onset'] == 0.0
        u = case.observe()['mean_velocity']
        assert u < case.onset_velocity() + 0.01
        case.step()
        assert case.t < 0.3
    assert 0.14 < case.onset_time < 0.25
    sus = case.state.kind == sph.SUSPENDED
    assert sus.sum() == case.onset_grains > 0
    assert np.all(case.state.pos[sus, 0] > 1.5 * D)    # carried off downstream, in the water
    assert np.all(np.abs(case.state.pos[sus, 1] - 0.5 * case.Hw) < 2 * dx)
    obs = case.observe()
    assert obs['scour_onset'] == 1.0 and obs['S_over_D'] >= 3 * dx / D - 1e-9
    assert abs(obs['x_at_S']) < 0.5 * D                 # under the pipe
    assert case.embedment() < 0.0                      # a gap under the pipe now
    assert case.bed.n_total() == case.bed.n_initial
    saved = case.state_dict()
    assert saved['scalars']['onset_time'] == case.onset_time
    n = case.onset_grains
    _run_until(case, case.t + 0.1)
    assert case.onset_grains == n                      # once
    case.load_state_dict(saved)
    assert case.onset_time == saved['scalars']['onset_time']


def test_the_onset_opens_the_same_tunnel_at_every_resolution():
    """``pipeline.onset_depth`` is a length: at D/dx = 10 and 20 the onset opens the sand to
    the same depth below the pipe (0.015 m = 3 and 6 rows), sand conserved; at D/dx = 5 it
    opens the 3 rows the model needs to carry a gap flow (0.03 m), as the case reports."""
    depth = {}
    for dx in (0.005, 0.0025, 0.01):
        case = build('pipeline_scour', _cfg(**{'solver.dx': dx, 'pipeline.water_depth': 0.1,
                                               'pipeline.length': 0.4,
                                               'pipeline.sand_upstream': 0.1,
                                               'pipeline.sand_downstream': 0.15,
                                               'pipeline.bed_depth': 0.04}))
        n = case._open_tunnel()
        assert n > 0 and case.bed.n_total() == case.bed.n_initial
        depth[dx] = case.scour_below_pipe()[0]
        assert case.info['onset_depth'] == pytest.approx(max(0.015, 3 * dx), rel=1e-12)
    assert depth[0.005] == pytest.approx(0.015, abs=1e-9)
    assert depth[0.0025] == pytest.approx(0.015, abs=1e-9)
    assert depth[0.01] == pytest.approx(0.03, abs=1e-9)


def test_no_onset_below_sumers_velocity_or_when_switched_off():
    for over in ({'pipeline.velocity': 0.09}, {'pipeline.onset': 'none'}):
        case = build('pipeline_scour', _cfg(**over))
        _run_until(case, 0.6)
        assert case.onset_time is None and case.onset_grains == 0, over
        assert not (case.state.kind == sph.SUSPENDED).any(), over
