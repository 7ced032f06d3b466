"""Loads on a structure and the piping safety factor (isph_twin/core/loads.py; issue 16,
mechanisms I and III), and the seawall case's load outputs.

- Still water in a tank: a "structure" made of the two side walls, modelled by the particles,
  carries the closed-form loads, F = rho g h^2 / 2 on each wall (opposite signs: zero net), and
  the moment of one wall about the foot of the other, within 1 %; a hydrostatic face from the
  same level gives the closed form to 1e-5 (1000 midpoints).
- The seawall at its start (the sea below the crest, no water on the land side): the landward
  force is the sea face's rho g eta^2 / 2 and the moment about the landward toe rho g eta^3 / 6
  (to 1e-5); nothing on the crest and the land face.
- The piping safety factor i_c / i_exit, capped at FS_CAP for small, zero, downward or
  non-finite exit gradients.
"""

import math

import numpy as np
import pytest

from isph_twin import params
from isph_twin.cases import build
from isph_twin.core import loads
from isph_twin.core import sph
from isph_twin.offline import runner


def test_tank_walls_as_one_structure_carry_the_closed_form_loads(still_tank):
    m = still_tank.model
    st = m.state
    w = 0.4
    h = np.count_nonzero(st.kind == sph.FLUID) * m.dx ** 2 / w
    rg = m.rho0 * abs(m.gz)
    top = h + 5 * m.dx
    left = loads.Face('left', (0.0, 0.0), (0.0, top), (1.0, 0.0))
    right = loads.Face('right', (w, 0.0), (w, top), (-1.0, 0.0))
    (fx, fz), mom, parts = loads.structure_load(m, [left, right], about=(w, 0.0))
    f0, m0 = rg * h * h / 2, rg * h ** 3 / 6
    # the water pushes the left wall to -x, the right one to +x
    assert parts['left'][0] == pytest.approx(-f0, rel=0.01)
    assert parts['right'][0] == pytest.approx(f0, rel=0.01)
    assert abs(fx) < 0.02 * f0 and fz == 0.0
    # about the right wall's foot: the right wall's push turns it towards +x (M > 0), the
    # left wall's towards -x
    assert parts['right'][2] == pytest.approx(m0, rel=0.01)
    assert parts['left'][2] == pytest.approx(-m0, rel=0.01)
    # the same face, hydrostatic from the level h
    hyd = loads.Face('right', (w, 0.0), (w, top), (-1.0, 0.0), 'hydrostatic')
    (hx, _), hm, _ = loads.structure_load(m, [hyd], about=(w, 0.0), level=h)
    assert hx == pytest.approx(f0, rel=1e-5) and hm == pytest.approx(m0, rel=1e-5)
    with pytest.raises(ValueError, match='needs a water level'):
        loads.structure_load(m, [hyd], about=(w, 0.0))


def test_seawall_start_load_is_the_sea_side_hydrostatic_push():
    cfg = params.defaults()
    eta = 0.15                                    # below the crest (0.2 m): no overflow
    cfg.update({'case': 'seawall_overflow', 'seawall.water_level': eta})
    case = build('seawall_overflow', params.validate(cfg))
    obs = case.observe()
    rg = case.model.rho0 * abs(case.model.gz)
    assert obs['seawall_fx'] == pytest.approx(rg * eta ** 2 / 2, rel=1e-5)
    assert obs['seawall_fx_sea'] == obs['seawall_fx'] and obs['seawall_fx_land'] == 0.0
    assert obs['seawall_moment'] == pytest.approx(rg * eta ** 3 / 6, rel=1e-5)
    assert obs['seawall_fz'] == 0.0
    assert obs['exit_gradient'] == 0.0 and obs['piping_safety_factor'] == loads.FS_CAP
    assert 'hydrostatic below the input water level' in case.info['load']
    # driven by an inflow instead: the level that gives its discharge by Honma's formula
    case.forcing_kind = 'inflow'
    case.set_inflow(1.0, 0.0, 0.0)
    from isph_twin.cases.scour import honma_discharge
    q, _ = honma_discharge(case.sea_level(), case.zc, case.c, case.g)
    assert q == pytest.approx(case.inflow_u * case.inflow_depth, rel=1e-9)


def test_piping_safety_factor_convention():
    ic = 0.36
    assert loads.piping_safety_factor(ic, 0.18) == pytest.approx(2.0)
    assert loads.piping_safety_factor(ic, ic) == pytest.approx(1.0)
    for small in (0.0, -0.5, ic / loads.FS_CAP, math.nan):
        assert loads.piping_safety_factor(ic, small) == loads.FS_CAP


def test_peaks_keep_extremes_with_their_times():
    p = loads.Peaks(('a', 'b'))
    for t, a in ((0.0, 1.0), (1.0, 3.0), (2.0, -2.0), (3.0, math.nan)):
        p.add(t, {'a': a})
    rep = p.report()
    assert rep['a'] == {'max': 3.0, 't_at_max': 1.0, 'min': -2.0, 't_at_min': 2.0}
    assert rep['b']['max'] is None
    # the run summary: only what was seen, with units and the safety factor's cap
    from types import SimpleNamespace
    case = SimpleNamespace(bed=SimpleNamespace(i_crit=0.36), info={})
    assert runner.load_summary(loads.Peaks(loads.LOAD_KEYS), case) == {}
    p = loads.Peaks(loads.LOAD_KEYS)
    p.add(0.5, {'exit_gradient': 0.18, 'piping_safety_factor': 2.0})
    s = runner.load_summary(p, case)
    assert s['piping_safety_factor']['min'] == 2.0 and s['piping_safety_factor']['cap'] == 100
    assert s['exit_gradient']['t_at_max'] == 0.5 and s['exit_gradient']['unit'] == '-'
    assert 'seawall_fx' not in s and s['i_crit'] == 0.36


def test_load_extremes_are_sampled_after_every_step():
    """A sea level raised for one step between outputs: the twin's load peaks hold its load,
    rho g eta^2 / 2 on the sea face, at that step's time although nothing observed it; a
    rollback to a snapshot takes back the peaks of the steps after it; the level of the
    configuration at the build is not a sample (the Kamaishi run's force maximum was the twin
    file's level at t = 0 before the first input, until this was fixed)."""
    from isph_twin.twin.twin import Twin
    cfg = params.defaults()
    cfg.update({'case': 'seawall_overflow', 'solver.dx': 0.02, 'seawall.land_length': 0.6,
                'seawall.bed_depth': 0.1, 'seawall.water_level': 0.15})
    tw = Twin(cfg)
    rg = 1000.0 * 9.81
    tw.step()
    tw.set_water_level(0.18)
    tw.step()
    t_peak = tw.t
    tw.set_water_level(0.15)
    for _ in range(3):
        tw.step()
    rep = tw.load_peaks.report()['seawall_fx_sea']
    assert rep['max'] == pytest.approx(rg * 0.18 ** 2 / 2, rel=1e-5)
    assert rep['t_at_max'] == t_peak
    assert rep['min'] == pytest.approx(rg * 0.15 ** 2 / 2, rel=1e-5) and rep['t_at_min'] == 0.0
    snap = tw.snapshot()
    tw.set_water_level(0.19)
    tw.step()
    assert tw.load_peaks.report()['seawall_fx_sea']['max'] == pytest.approx(
        rg * 0.19 ** 2 / 2, rel=1e-5)
    tw.restore(snap)
    assert tw.load_peaks.report()['seawall_fx_sea'] == rep
    # a reset clears them; the first step samples the start with the input then in force
    tw.reset()
    assert tw.load_peaks.report()['seawall_fx_sea']['max'] is None
    tw.set_water_level(0.17)
    tw.step()
    rep = tw.load_peaks.report()['seawall_fx_sea']
    assert rep['max'] == pytest.approx(rg * 0.17 ** 2 / 2, rel=1e-5) and rep['t_at_max'] == 0.0


def test_offline_run_writes_the_loads_to_series_summary_mcap_and_rerun(tmp_path):
    """``run_case`` of a coarse lab seawall (overflowing, 0.1 s) with the MCAP and Rerun sinks:
    series.csv has the load, seepage and probe columns, summary.json their extremes, the bag
    the node's load topics and the .rrd their series."""
    import csv
    import json

    from isph_twin.io import bagio
    from isph_twin.io.rerun_view import read_recording
    from isph_twin.io.sinks import McapSink
    from isph_twin.io.sinks import RerunSink
    cfg = params.defaults()
    cfg.update({'case': 'seawall_overflow', 'solver.dx': 0.02, 'seawall.land_length': 0.6,
                'seawall.bed_depth': 0.1, 'probes.points': '0.0,0.01; 0.0,0.05',
                'output_interval': 0.05, 'rerun.color_by': 'head'})
    cfg = params.validate(cfg)
    sinks = [McapSink(cfg, str(tmp_path / 'mcap')), RerunSink(cfg, path=str(tmp_path / 'r.rrd'))]
    s = runner.run_case(cfg, out_dir=str(tmp_path), duration=0.1, progress=False, sinks=sinks)
    assert s['status'] == 'ok'
    with open(tmp_path / 'series.csv', newline='') as f:
        rows = list(csv.DictReader(f))
    for k in ('seawall_fx', 'seawall_moment', 'exit_gradient', 'piping_safety_factor',
              'probe_0', 'probe_1'):
        assert k in rows[0], k
    rg = 1000.0 * 9.81
    # the sea side at the configured level (0.26 m, over the 0.2-m crest): hydrostatic
    # over the whole face, rho g (eta h - h^2/2) for h = 0.2
    assert float(rows[0]['seawall_fx_sea']) == pytest.approx(rg * (0.26 * 0.2 - 0.02), 1e-5)
    with open(tmp_path / 'summary.json') as f:
        loads_ = json.load(f)['loads']
    assert loads_['seawall_fx']['unit'] == 'N/m' and loads_['piping_safety_factor']['cap'] == 100
    # sampled after every step: at least the largest recorded row
    assert loads_['sampled'] == 'after every step'
    assert loads_['seawall_fx']['max'] >= max(float(r['seawall_fx']) for r in rows)
    with bagio.open_bag(str(tmp_path / 'mcap')) as bag:
        counts = {n: t.count for n, t in bag.topics.items()}
    for t in ('/seawall_load', '/piping_safety_factor', '/probe_pressure_0',
              '/probe_pressure_1'):
        assert counts[t] == len(rows), (t, counts)
    rec = read_recording(str(tmp_path / 'r.rrd'))
    assert len(rec['/series/seawall_fx']['sim_time']) == len(rows)


def test_rerun_colours_water_and_sand_by_hydraulic_head(tmp_path):
    """``rerun.color_by = head``: the colour map of P/(rho0 g) + z over the frame's range: still
    water (uniform head, the lowest here) is one colour, the map's bottom, whatever its depth;
    a seeping sand column (head falling upward) runs down the map from its bottom, the highest
    head, the map's top; walls keep their grey."""
    from isph_twin.io import rerun_view as rv
    rg = 1000.0 * 9.81
    z = np.repeat(np.arange(10) * 0.01, 3)
    x = np.tile([0.0, 0.01, 0.02], 10)
    pos = np.column_stack([np.concatenate([x, x + 0.1, [0.5]]), np.concatenate([z, z, [0.0]])])
    head = np.concatenate([np.full(30, 0.2), 0.3 - 0.5 * z, [0.0]])    # water, sand, wall
    p = rg * (head - pos[:, 1])
    kind = np.array([0] * 30 + [2] * 30 + [1], np.uint8)
    path = tmp_path / 'head.rrd'
    with rv.RerunLogger(path=path, fps=0.0, dx=0.01, color_by='head', rho_g=rg) as lg:
        lg.log_frame(0.0, 0, {'pos': pos, 'p': p, 'vel': np.zeros_like(pos), 'kind': kind})
    rec = rv.read_recording(path)
    col = {k: rec[f'/scene/particles/{k}']['components']['Points2D:colors'][0][:, :3]
           for k in ('water', 'bed_sand', 'wall')}
    lo, hi = 0.2, 0.3                       # the range of the frame's water and sand heads
    assert np.array_equal(col['water'], rv.colormap(np.full(30, lo), hi, lo))
    assert len({tuple(c) for c in col['water']}) == 1
    zs = rec['/scene/particles/bed_sand']['components']['Points2D:positions'][0][:, 1]
    # (the head is float32 in the frame: one step of the 256-entry map either way)
    want = rv.colormap(0.3 - 0.5 * zs.astype(float), hi, lo).astype(int)
    assert np.abs(col['bed_sand'].astype(int) - want).max() <= 3
    assert tuple(col['bed_sand'][np.argmin(zs)]) == tuple(rv.colormap([hi], hi, lo)[0])
    assert tuple(col['wall'][0]) == rv.KIND_COLORS[1]
