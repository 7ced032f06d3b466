"""The node's logic without DDS: input checks, the forcing series, pacing, warnings, parameter
descriptors, the command line, and the Runner driving the real Twin (coarse vertical jet) with a
hand-driven clock."""

import math
import threading

import pytest

from isph_twin import params
from isph_twin.ros import driver
from isph_twin.ros import node
from isph_twin.ros.driver import InputGate
from isph_twin.ros.driver import Runner
from isph_twin.twin.forcing import ForcingSeries
from isph_twin.twin.forcing import InputRejected
import node_client

S = 1_000_000_000
T0 = 1_700_000_000 * S          # an input time axis in the present


# ----------------------------------------------------------------------------- input gate
@pytest.mark.parametrize('values, frame, stamp, what', [
    ((0.0, 0.0, math.nan), '', T0, 'nonfinite'),
    ((0.0, math.inf, -1.0), '', T0, 'nonfinite'),
    ((0.0, 0.0, -1.0), 'base_link', T0, 'frame'),
    ((0.0, 0.0, -1.0), '', 0, 'stamp'),
    ((0.0, 0.0, -1.0), '', T0 + 11 * S, 'stamp'),          # 11 s ahead of the clock
])
def test_gate_rejects_with_the_failed_check(values, frame, stamp, what):
    gate = InputGate()
    with pytest.raises(InputRejected) as err:
        gate.check('inflow', stamp, frame, values, 'isph_twin', now_ns=T0, max_future_ns=10 * S)
    assert err.value.what == what
    assert 'inflow' in str(err.value)
    assert gate.newest == {}                  # a rejected sample leaves no trace


def test_gate_orders_stamps_per_input_and_accepts_the_model_frame():
    gate = InputGate()
    gate.check('inflow', T0, 'isph_twin', (0.0, 0.0, -1.0), 'isph_twin')
    gate.check('inflow', T0, '', (0.0, 0.0, -1.0), 'isph_twin')       # equal: accepted
    gate.check('water_level', T0 - S, '', (0.3,), 'isph_twin')         # other input: own order
    with pytest.raises(InputRejected, match='backwards by 0.000001 s') as err:
        gate.check('inflow', T0 - 1000, '', (0.0, 0.0, -1.0), 'isph_twin')
    assert err.value.what == 'stamp'
    gate.check('inflow', T0 + 1, '', (0.0, 0.0, -1.0), 'isph_twin')
    assert gate.newest == {'inflow': T0 + 1, 'water_level': T0 - S}


def test_gate_future_check_is_off_without_a_clock_or_limit():
    gate = InputGate()
    gate.check('inflow', T0 + 100 * S, '', (0.0, 0.0, -1.0), 'f', now_ns=0, max_future_ns=S)
    gate.check('inflow', T0 + 200 * S, '', (0.0, 0.0, -1.0), 'f', now_ns=T0, max_future_ns=0)


# ----------------------------------------------------------------------------- forcing series
def test_series_interpolates_and_holds():
    fs = ForcingSeries('inflow')
    assert fs.at(T0) is None
    fs.add(T0, (0.0, 0.0, -1.0))
    fs.add(T0 + S, (0.0, 0.0, -3.0))
    fs.add(T0 + 3 * S, (1.0, 0.0, -3.0))
    assert fs.at(T0 - 5 * S) == (0.0, 0.0, -1.0)                 # before the first: held
    assert fs.at(T0 + S // 4) == pytest.approx((0.0, 0.0, -1.5))
    assert fs.at(T0 + 2 * S) == pytest.approx((0.5, 0.0, -3.0))
    assert fs.at(T0 + 100 * S) == (1.0, 0.0, -3.0)               # after the newest: held
    assert fs.newest == (T0 + 3 * S, (1.0, 0.0, -3.0))


def test_series_equal_stamp_replaces_backwards_raises():
    fs = ForcingSeries('water_level')
    fs.add(T0, (1.0,))
    fs.add(T0, (2.0,))
    assert len(fs) == 1 and fs.at(T0) == (2.0,)
    with pytest.raises(InputRejected):
        fs.add(T0 - 1, (3.0,))
    with pytest.raises(ValueError, match='components'):
        fs.add(T0 + 1, (3.0, 4.0))


def test_series_prune_keeps_the_bracket_and_maxlen_drops_the_oldest():
    fs = ForcingSeries('water_level', maxlen=4)
    for i in range(6):
        fs.add(T0 + i * S, (float(i),))
    assert len(fs) == 4 and fs.at(T0) == (2.0,)          # 0 and 1 dropped
    fs.prune(T0 + 3 * S + S // 2)
    assert len(fs) == 3                                  # 3, 4, 5
    assert fs.at(T0 + 3 * S + S // 2) == pytest.approx((3.5,))
    fs.restart()
    assert len(fs) == 1 and fs.newest == (T0 + 5 * S, (5.0,))
    with pytest.raises(ValueError):
        ForcingSeries('water_level', maxlen=1)


# ----------------------------------------------------------------------------- pacing
def test_pacing_targets():
    assert driver.pacing_target_ns('free', T0, T0, T0 + S) is None
    assert driver.pacing_target_ns('input', T0, T0, T0 + 7 * S) == T0
    # realtime: the newest stamp plus the clock time since it arrived
    assert driver.pacing_target_ns('realtime', T0, T0 + S, T0 + 3 * S) == T0 + 2 * S
    # a clock that went back (a looping /clock) never pulls the target before the stamp
    assert driver.pacing_target_ns('realtime', T0, T0 + S, T0) == T0
    with pytest.raises(ValueError):
        driver.pacing_target_ns('asap', T0, T0, T0)


def test_throttle_counts_what_it_held_back():
    now = [0.0]
    th = driver.Throttle(clock=lambda: now[0])
    assert th('a', 5.0) == 0
    assert th('a', 5.0) is None and th('a', 5.0) is None
    assert th('b', 5.0) == 0                       # keys are independent
    now[0] = 5.0
    assert th('a', 5.0) == 2
    assert th('a', 0.0) == 0                       # period 0: every message


# ----------------------------------------------------------------------------- parameters
def test_descriptors_carry_ranges_descriptions_and_read_only():
    from rcl_interfaces.msg import ParameterType
    d = node._descriptor(params.PARAMS['solver.dx'], read_only=not driver.is_live('solver.dx'))
    assert d.read_only and d.type == ParameterType.PARAMETER_DOUBLE
    assert d.floating_point_range[0].from_value == 1.0e-5
    assert d.floating_point_range[0].to_value == 10.0
    assert d.floating_point_range[0].step == 0.0
    assert '[m]' in d.description
    name = 'node.particles_decimation'
    d = node._descriptor(params.PARAMS[name], read_only=not driver.is_live(name))
    assert not d.read_only and d.type == ParameterType.PARAMETER_INTEGER
    assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (1, 1000000)
    d = node._descriptor(params.PARAMS['node.pacing'], read_only=False)
    assert d.type == ParameterType.PARAMETER_STRING
    assert d.additional_constraints == 'one of: realtime, input, free'
    assert node._descriptor(params.PARAMS['sand.erosion'], True).type == \
        ParameterType.PARAMETER_BOOL


def test_only_node_parameters_are_live_and_queue_sizes_are_not():
    live = {n for n in params.PARAMS if driver.is_live(n)}
    assert 'node.particles_rate' in live and 'node.frame_id' in live
    assert not live & {'case', 'solver.dx', 'node.input_queue', 'node.forcing_backlog'}
    assert all(n.startswith('node.') for n in live)


def test_cloud_rate_limit():
    s = params.defaults()
    s.update({'node.particles_rate': 10.0, 'node.particles_decimation': 1,
              'node.max_cloud_rate': 1.0})
    driver.check_cloud_rate(3000, s)                       # 10 Hz * 3000 * 28 B = 0.84 MB/s
    with pytest.raises(ValueError, match='unsafe.*MB/s'):
        driver.check_cloud_rate(4000, s)                   # 1.12 MB/s
    s['node.particles_decimation'] = 2
    driver.check_cloud_rate(4000, s)


@pytest.mark.parametrize('frame', ['', '/map', 'a b'])
def test_bad_frame_ids(frame):
    with pytest.raises(ValueError, match='node.frame_id'):
        driver.check_frame_id(frame)


def test_ros_argv_puts_the_default_config_first(monkeypatch):
    monkeypatch.setattr(node, 'default_params_file', lambda: '/share/twin_node.yaml')
    assert node.ros_argv('x', ['--ros-args', '-p', 'node.pacing:=free']) == [
        'x', '--ros-args', '--params-file', '/share/twin_node.yaml', '--',
        '--ros-args', '-p', 'node.pacing:=free']
    # the user's own params file replaces the default; an explicit config always comes first
    assert node.ros_argv('x', ['--ros-args', '--params-file', 'a.yaml']) == [
        'x', '--ros-args', '--params-file', 'a.yaml']
    assert node.ros_argv('x', ['--ros-args', '--params-file', 'a.yaml'], 'b.yaml') == [
        'x', '--ros-args', '--params-file', 'b.yaml', '--', '--ros-args', '--params-file',
        'a.yaml']
    monkeypatch.setattr(node, 'default_params_file', lambda: None)
    assert node.ros_argv('x', []) == ['x']


def test_default_params_file_is_the_shipped_twin_config():
    path = node.default_params_file()
    assert path is not None and path.endswith('config/twin_node.yaml')
    cfg = params.load_config(path)
    assert cfg['case'] in ('vertical_jet', 'seawall_overflow')


# ----------------------------------------------------------------------------- Runner
class Clock:
    def __init__(self, ns):
        self.ns = ns

    def __call__(self):
        return self.ns


class Log:
    def __init__(self):
        self.lines = []

    def info(self, msg):
        self.lines.append(('info', msg))

    def warning(self, msg):
        self.lines.append(('warning', msg))

    def error(self, msg):
        self.lines.append(('error', msg))

    def count(self, level, text):
        return sum(1 for lv, m in self.lines if lv == level and text in m)


class Sink:
    def __init__(self):
        self.out = []

    def publish_scour(self, stamp, sc):
        self.out.append(('scour', stamp, sc))

    def publish_bed_profile(self, stamp, prof):
        self.out.append(('bed_profile', stamp, prof))

    def publish_particles(self, stamp, parts):
        self.out.append(('particles', stamp, parts))

    def of(self, topic):
        return [o for o in self.out if o[0] == topic]


@pytest.fixture(scope='module')
def twin():
    from isph_twin.twin.twin import Twin
    return Twin(node_client.twin_cfg())


def _runner(twin, clock, **settings):
    twin.reset()
    s = driver.node_settings(params.defaults())
    s.update({'node.warn_throttle': 0.0, 'node.scour_rate': 1000.0})
    s.update(settings)
    log, sink = Log(), Sink()
    return Runner(twin, s, clock, sink, log), log, sink


def _inflow(r, stamp, vz, clock):
    r.offer('inflow', stamp, (0.0, 0.0, vz), clock())


def test_runner_waits_for_the_driving_input_then_follows_it(twin):
    clock = Clock(T0)
    r, log, sink = _runner(twin, clock, **{'node.pacing': 'free'})
    r.start_outputs()
    assert [o[0] for o in sink.out] == ['scour', 'bed_profile', 'particles']
    assert sink.out[0][1] == T0 and sink.out[0][2]['max_depth'] == 0.0
    r.iterate()
    assert r.state == 'waiting' and r.steps == 0 and twin.t == 0.0
    _inflow(r, T0 + 5 * S, -1.0, clock)
    _inflow(r, T0 + 6 * S, -3.0, clock)
    seen = []
    while r.steps < 6:
        t_before = r.sim_t
        r.iterate()
        seen.append((t_before, r.forcing))
        # the Twin got the interpolated inflow: speed = -linear.z
        assert twin.drive_value() == pytest.approx(-r.forcing[2])
    assert r.state == 'running' and r.t0_ns == T0 + 5 * S     # origin: first driving sample
    for t, f in seen:
        assert f == pytest.approx((0.0, 0.0, -1.0 - 2.0 * t))
    assert twin.t > 0.01
    # outputs carry the simulated time on the input axis
    stamp = sink.of('scour')[-1][1]
    assert stamp == T0 + 5 * S + round(r.sim_t * S)


def test_diagnostics_give_the_depth_with_its_resolution_error(twin):
    """The diagnostics report the maximum depth with whether it is a lower bound and the
    configuration's resolution error (or 'not estimated')."""
    clock = Clock(T0)
    r, log, sink = _runner(twin, clock, **{'node.pacing': 'free'})
    r.start_outputs()
    values = r.report()[2]
    assert values['max_scour_depth_resolution_error'] == 'not estimated'
    assert values['max_scour_depth_is_lower_bound'] is False
    twin.case.bed.resolution_error = 0.02
    try:
        r.start_outputs()
        assert r.report()[2]['max_scour_depth_resolution_error'] == 0.02
    finally:
        twin.case.bed.resolution_error = None


def test_runner_realtime_pacing_stops_at_the_input_clock(twin):
    clock = Clock(T0)
    r, log, sink = _runner(twin, clock, **{'node.pacing': 'realtime'})
    _inflow(r, T0, -1.0, clock)
    r.iterate()
    assert r.steps == 0 and r.state == 'running'    # the model is at the input clock: waits
    clock.ns += 3 * S // 100                         # the clock 30 ms on
    for _ in range(60):
        r.iterate()
    # the model trails the clock by less than one step, never runs ahead
    assert 0.03 - r.last_dt < r.sim_t <= 0.03 + 1e-9
    assert r.idle_steps == 0 and r.last_dt <= 0.002   # the jet is asked to flow: no idling
    steps = r.steps
    for _ in range(3):
        r.iterate()
    assert r.steps == steps            # caught up with the clock: waits
    level, message, values = r.report()
    assert level == 'OK' and values['state'] == 'running'
    lag = values['lag_clock']
    assert -1e-9 <= lag < 0.002
    # the clock runs away (a slow solver): WARN with the lag
    clock.ns += 30 * S
    level, message, values = r.report()
    assert level == 'WARN' and 'lagging' in message
    assert values['lag_clock'] == pytest.approx(30.0 + lag, abs=1e-9)
    assert log.count('warning', 'lagging') == 1
    # ... and no driving input for 30 s (input_timeout 5 s)
    assert 'no inflow for 30' in message


def test_runner_realtime_pacing_idles_up_to_the_input_clock(twin):
    """Nothing flows (zero inflow, water at rest), idle interval 1 s as in the seawall twin:
    the idle jumps end at the input clock instead of running whole intervals ahead of it and
    then trailing it by up to one interval (2.0 s at a clock of 2.5 s): the model stays within
    driver.IDLE_PACE_S behind the clock, never ahead, in at most 20 passes per clock second."""
    clock = Clock(T0)
    r, log, sink = _runner(twin, clock, **{'node.pacing': 'realtime'})
    kept = twin.case.idle_interval
    twin.case.idle_interval = 1.0
    try:
        _inflow(r, T0, 0.0, clock)
        for advance in (2.5, 0.3, 10.0):
            clock.ns += round(advance * S)
            for _ in range(300):
                n = r.steps
                r.iterate()
                if r.steps == n:         # at the clock: it waits (each wait sleeps)
                    break
            lag = r.report()[2]['lag_clock']
            assert 0.0 <= lag < driver.IDLE_PACE_S
        assert r.idle_steps == r.steps and r.steps <= 20 * 12.8 + 3
        # the flow starts: real steps again, still never ahead of the clock
        _inflow(r, clock.ns, -1.0, clock)
        clock.ns += S // 10
        for _ in range(300):
            n = r.steps
            r.iterate()
            if r.steps == n:
                break
        assert r.idle_steps < r.steps
        assert -1e-9 <= r.report()[2]['lag_clock'] < 0.01
    finally:
        twin.case.idle_interval = kept


def test_runner_input_pacing_stops_at_the_newest_stamp(twin):
    clock = Clock(T0)
    r, log, sink = _runner(twin, clock, **{'node.pacing': 'input'})
    _inflow(r, T0, -1.0, clock)
    _inflow(r, T0 + 3 * S // 100, -1.0, clock)        # newest: 0.03 s
    clock.ns += 100 * S
    for _ in range(60):
        n = r.steps
        r.iterate()
        if r.steps == n:               # stopped by itself
            break
    assert 0.03 - r.last_dt < r.sim_t <= 0.03 + 1e-9
    r.iterate()
    assert r.steps == n


def test_runner_counts_rejections_and_records_the_other_input(twin):
    clock = Clock(T0)
    r, log, sink = _runner(twin, clock, **{'node.pacing': 'free'})
    _inflow(r, T0, -1.0, clock)
    _inflow(r, T0 + S, 2.0, clock)                   # points up: the Twin refuses it
    r.offer('inflow', T0 + 2 * S, (0.5, 0.0, -1.0), clock())   # horizontal: refused
    r.offer('water_level', T0, (0.4,), clock())
    r.offer('water_level', T0 + S, (0.5,), clock())
    r.reject('inflow', InputRejected('nonfinite', 'inflow: non-finite value nan'))
    r.iterate()
    assert r.rejected == 3
    assert r.rejected_by == {'inflow.range': 2, 'inflow.nonfinite': 1}
    assert r.series.newest == (T0, (0.0, 0.0, -1.0))
    assert r.recorded['water_level'] == (T0 + S, (0.5,))
    assert log.count('warning', 'recorded but not applied') == 1
    assert log.count('warning', 'rejected input') == 3
    level, message, values = r.report()
    assert level == 'WARN' and '3 input(s) rejected' in message
    assert values['rejected_inputs'] == 3 and values['recorded_water_level'] == '0.5'
    level, message, values = r.report()
    assert level == 'OK'                             # nothing new since the last report


def test_runner_pause_resume_and_reset(twin):
    clock = Clock(T0)
    r, log, sink = _runner(twin, clock, **{'node.pacing': 'realtime'})
    _inflow(r, T0, -1.0, clock)
    clock.ns += 3 * S // 100
    for _ in range(60):
        r.iterate()
    assert 0.03 - r.last_dt < r.sim_t <= 0.03 + 1e-9
    r.request('pause')
    r.iterate()
    assert r.state == 'paused'
    t_paused, steps = r.sim_t, r.steps
    clock.ns += 5 * S
    r.iterate()
    assert r.steps == steps
    lag_before = (clock.ns - 5 * S - r.t0_ns) / S - r.sim_t
    r.request('resume')
    r.iterate()
    assert r.state == 'running'
    # the 5 s pause is not caught up: the origin moved with it
    lag_after = (clock.ns - r.t0_ns) / S - t_paused
    assert lag_after == pytest.approx(lag_before, abs=1e-6)
    r.request('reset')
    n_out = len(sink.out)
    r.iterate()
    assert twin.t < 0.01 and r.steps <= 1
    assert [o[0] for o in sink.out[n_out:n_out + 3]] == ['scour', 'bed_profile', 'particles']
    assert sink.out[n_out][2]['max_depth'] == 0.0
    assert sink.out[n_out][1] == clock.ns            # model time 0 = the input clock now


def test_runner_reports_divergence_and_reset_recovers(twin, monkeypatch):
    from isph_twin.core.solver import SimulationDiverged
    clock = Clock(T0)
    r, log, sink = _runner(twin, clock, **{'node.pacing': 'free'})
    _inflow(r, T0, -1.0, clock)
    r.iterate()
    good = len(sink.out)

    def boom(idle_until=None):
        raise SimulationDiverged('non-finite velocity at particle 7')
    monkeypatch.setattr(twin, 'step', boom)
    r.iterate()
    assert r.state == 'diverged'
    level, message, values = r.report()
    assert level == 'ERROR' and 'particle 7' in message and 'particle 7' in values['error']
    assert log.count('error', 'diverged') == 1
    r.iterate()
    assert len(sink.out) == good                     # nothing published from a bad state
    monkeypatch.undo()
    r.request('reset')
    r.iterate()
    r.iterate()
    assert r.state == 'running' and r.steps >= 1 and r.error == ''


def test_worker_survives_an_unexpected_exception(twin, monkeypatch):
    clock = Clock(T0)
    r, log, sink = _runner(twin, clock, **{'node.pacing': 'free'})

    def bug(idle_until=None):
        raise KeyError('bug')
    monkeypatch.setattr(twin, 'step', bug)
    _inflow(r, T0, -1.0, clock)
    th = threading.Thread(target=r.run)
    th.start()
    try:
        for _ in range(200):
            if r.state == 'failed':
                break
            th.join(0.01)
        assert r.state == 'failed' and 'KeyError' in r.error
        assert th.is_alive()                         # still serving
        assert r.report()[0] == 'ERROR'
    finally:
        r.stop()
        th.join(5)
    assert not th.is_alive()


def test_twin_node_config_builds_and_matches_the_vertical_jet_twin_config():
    """config/twin_node.yaml builds an inflow-driven Twin and repeats
    config/vertical_jet_twin.yaml's model values."""
    import os
    from isph_twin.twin.twin import Twin
    root = node_client.ROOT
    mine = params.load_config(os.path.join(root, 'config', 'twin_node.yaml'))
    tw = Twin(mine)
    assert tw.forcing_kind == 'inflow' and tw.dx == 0.025
    theirs = params.load_config(os.path.join(root, 'config', 'vertical_jet_twin.yaml'))
    diff = {n for n in params.PARAMS if not n.startswith('node.') and mine[n] != theirs[n]}
    assert not diff, (
        f'twin_node.yaml and vertical_jet_twin.yaml differ in {sorted(diff)}')


def test_cli_node_subcommand(capsys):
    from isph_twin import cli
    assert cli.main(['node', '--help']) == 0
    out = capsys.readouterr().out
    assert 'usage: isph-twin node' in out and '--ros-args' in out
    assert cli.main(['node', '--config', '/no/such/file.yaml']) == 2
    assert 'config file not found' in capsys.readouterr().err


# ----------------------------------------------------------------------------- supervised
def _supervised(twin, clock, ck_dir=None, **settings):
    from isph_twin.twin.supervisor import Supervisor
    r, log, sink = _runner(twin, clock, **settings)
    sup = Supervisor(twin, max_retries=2, dt_factor=0.5)
    ck = None
    if ck_dir is not None:
        from isph_twin.twin.checkpoint import Checkpointer
        ck = Checkpointer(twin, ck_dir, every_s=0.0, keep=2, supervisor=sup)
    s = dict(r.settings)
    return Runner(twin, s, clock, sink, log, supervisor=sup, checkpointer=ck), log, sink


def test_supervised_runner_recovers_from_a_fault_then_stops_at_error_and_reset_clears(
        twin, monkeypatch):
    """A transient fault: rolled back, retried with a halved step, diagnostics WARN
    (RECOVERING); a persistent one: ERROR after max_retries retries, the last good state is
    published again and held; ~/reset clears it."""
    from isph_twin.core.solver import SimulationDiverged
    clock = Clock(T0)
    r, log, sink = _supervised(twin, clock, **{'node.pacing': 'free'})
    _inflow(r, T0, -1.0, clock)
    for _ in range(3):
        r.iterate()
    assert r.steps == 3 and r.sup.state == 'OK'
    t_good = twin.t
    real_step = type(twin).step
    fail = {'n': 1}

    def flaky(self=twin, idle_until=None):
        if fail['n'] > 0:
            fail['n'] -= 1
            raise SimulationDiverged('non-finite velocity at particle 7', kind='nonfinite')
        return real_step(self, idle_until=idle_until)
    monkeypatch.setattr(twin, 'step', flaky)
    r.iterate()                                      # the fault: rolled back
    assert r.sup.state == 'RECOVERING' and twin.t == t_good and r.sim_t == t_good
    level, message, values = r.report()
    assert level == 'WARN' and 'recovering' in message and 'nonfinite' in message
    assert values['supervisor'] == 'RECOVERING'
    assert values['supervisor.faults_nonfinite'] == 1
    assert values['supervisor.dt_scale'] == 0.5 and values['supervisor.rollbacks'] == 1
    assert log.count('warning', 'fault nonfinite') == 1
    r.iterate()                                      # the retry goes through
    assert r.state == 'running' and twin.t > t_good and r.steps == 4
    # a persistent fault: 1 + max_retries attempts, then ERROR with the last good state held
    fail['n'] = 10 ** 6
    t_good = twin.t
    n_out = len(sink.out)
    for _ in range(5):
        r.iterate()
    assert r.state == 'error' and r.sup.state == 'ERROR' and twin.t == t_good
    assert fail['n'] == 10 ** 6 - 3                  # 1 + 2 retries, no more attempts
    assert [o[0] for o in sink.out[n_out:]] == ['scour', 'bed_profile', 'particles']
    assert sink.out[-1][1] == r.stamp_ns()           # the last good state, re-published
    level, message, values = r.report()
    assert level == 'ERROR' and 'supervisor.max_retries = 2' in message
    assert values['supervisor.errors'] == 1 and values['supervisor.consecutive_failures'] == 3
    assert log.count('error', 'holding the last good state') == 1
    monkeypatch.undo()
    r.request('reset')
    r.iterate()
    r.iterate()
    assert r.state == 'running' and r.sup.state == 'OK' and r.steps >= 1
    assert r.report()[0] == 'OK'


def test_worker_writes_a_checkpoint_at_stop_and_a_resumed_runner_keeps_its_time(
        twin, tmp_path):
    from isph_twin.twin import checkpoint
    from isph_twin.twin.twin import Twin
    clock = Clock(T0)
    r, log, sink = _supervised(twin, clock, ck_dir=tmp_path / 'ck', **{'node.pacing': 'free'})
    _inflow(r, T0, -1.0, clock)
    th = threading.Thread(target=r.run)
    th.start()
    try:
        for _ in range(500):
            if r.steps >= 4:
                break
            th.join(0.01)
    finally:
        r.stop()
        th.join(30)
    assert not th.is_alive() and r.steps >= 4
    files = checkpoint.checkpoint_files(tmp_path / 'ck')
    assert len(files) == 1 and log.count('info', 'checkpoint at t = ') == 1
    meta = checkpoint.read_metadata(files[0])
    assert meta['t'] == twin.t == r.sim_t > 0.0
    # resume: model time t_ckpt is the first driving stamp
    tw2 = Twin(node_client.twin_cfg())
    checkpoint.restore_into(tw2, files[0])
    r2 = Runner(tw2, dict(r.settings), clock, Sink(), Log())
    assert r2.sim_t == meta['t']
    _inflow(r2, T0 + 50 * S, -1.0, clock)
    r2.iterate()
    assert r2.t0_ns == T0 + 50 * S - round(meta['t'] * S)
    assert r2.steps == 1 and r2.sim_t > meta['t']


def test_cli_node_options_become_string_parameters_after_the_ros_args():
    from isph_twin import cli
    args = cli.build_parser().parse_args(
        ['node', '--mcap', 'out/1', '--rerun', "it's.rrd", '--resume', 'ck',
         '--checkpoint-dir', 'true', '--ros-args', '-p', 'record.dir:=x'])
    got = cli.node_ros_args(args)
    assert got == ['--ros-args', '-p', 'record.dir:=x', '-p', "record.dir:='out/1'",
                   '-p', "rerun.file:='it''s.rrd'", '-p', "checkpoint.resume:='ck'",
                   '-p', "checkpoint.dir:='true'"]
    assert cli.node_ros_args(cli.build_parser().parse_args(['node'])) == []
