"""The node's load and seepage outputs over DDS (issue 16): a coarse lab seawall
(``python -m isph_twin.cli node``, own process, ROS_DOMAIN_ID 47, localhost discovery) with two
probes on the landward face, recording MCAP and Rerun, driven by sea levels below the crest
(the land side stays dry and the model idles: the load is the sea side's alone).

- ``seawall_load`` (geometry_msgs/WrenchStamped): force.x = rho g eta^2 / 2 [N/m] and torque.y
  = rho g eta^3 / 6 [N m/m] about the landward toe for the level eta in force, within 0.1 %;
  stamped like ``scour_depth_stamped``, in the model frame; it follows a new level;
- ``piping_safety_factor`` (std_msgs/Float64): the cap, 100, with no seepage;
- ``probe_pressure_<k>`` (sensor_msgs/FluidPressure): a dry probe reads the atmosphere;
- the diagnostics carry the load's maximum with its time; the bag and the .rrd hold the new
  topics and series, and ``mcap2rrd`` turns the bag's load topics into the same series;
- bad probe points and out-of-range load parameters stop the node at start-up (exit 2) with
  the reason;
- the worker without DDS (:class:`isph_twin.ros.driver.Runner`): publish_loads gets the
  twin's observed load at node.load_rate (0 switches it off), the diagnostics its maximum, a
  reset clears the maxima.
"""

import signal

import numpy as np
import pytest

from isph_twin.io import bagio
from isph_twin.io import ros_conv
import node_client as nc

DOMAIN = 47
RHO_G = 1000.0 * 9.81
SEAWALL = {
    'case': 'seawall_overflow',
    'solver.dx': 0.02,
    'seawall.land_length': 0.6,
    'seawall.bed_depth': 0.1,
    'seawall.water_level': 0.15,
    'probes.points': '0.0,0.01; 0.0,0.05',
    'node.load_rate': 20.0,
    'node.diagnostics_rate': 4.0,
    'node.lag_warn': 1000.0,
    'node.pacing': 'realtime',
    'rerun.fps': 20.0,
}


@pytest.mark.parametrize('arg, reason', [
    ('probes.points:=1,2,3', 'probes.points: probe 0'),
    ('probes.atmosphere:=-1.0', 'probes.atmosphere: -1.0 [Pa] is below the minimum 0.0'),
    ('node.load_rate:=-1.0', 'node.load_rate: -1.0 [Hz] is below the minimum 0.0'),
])
def test_bad_load_parameters_exit_2_with_the_reason(tmp_path, arg, reason):
    path = nc.write_params_file(tmp_path / 'seawall.yaml', SEAWALL)
    proc = nc.NodeProcess(['--ros-args', '--params-file', path, '-p', arg], DOMAIN,
                          tmp_path / 'node.log')
    code = proc.wait(90)
    out = proc.output()
    proc.stop()
    assert code == 2 and reason in out, out
    assert 'Traceback' not in out


class _Sink:
    def __init__(self):
        self.loads = []

    def publish_scour(self, stamp, sc):
        pass

    def publish_bed_profile(self, stamp, prof):
        pass

    def publish_particles(self, stamp, parts):
        pass

    def publish_loads(self, stamp, obs):
        self.loads.append((stamp, obs))


class _Log:
    def info(self, msg):
        pass

    warning = error = info


def test_runner_publishes_the_load_and_keeps_its_maximum():
    from isph_twin import params
    from isph_twin.ros import driver
    from isph_twin.twin.twin import Twin
    cfg = params.defaults()
    cfg.update({k: v for k, v in SEAWALL.items() if not k.startswith(('node.', 'rerun.'))})
    tw = Twin(cfg)
    settings = driver.node_settings(params.defaults())
    settings.update({'node.load_rate': 1000.0, 'node.pacing': 'free'})
    clock = [1_000_000_000]
    sink = _Sink()
    r = driver.Runner(tw, settings, lambda: clock[0], sink, _Log(),
                      monotonic=lambda: clock[0] * 1e-9)
    r.start_outputs()
    stamp, obs = sink.loads[-1]
    assert obs['seawall_fx'] == pytest.approx(RHO_G * 0.15 ** 2 / 2, rel=1e-3)
    assert set(obs) >= {'seawall_moment', 'exit_gradient', 'piping_safety_factor', 'probe_0',
                        'probe_1'}
    for level in (0.18, 0.16):
        r.offer('water_level', clock[0], (level,), clock[0])
        clock[0] += 100_000_000
        r.iterate()
        r.iterate()
    assert sink.loads[-1][1]['seawall_fx'] == pytest.approx(RHO_G * 0.16 ** 2 / 2, rel=1e-3)
    _, _, values = r.report()
    assert values['seawall_fx_max'] == pytest.approx(RHO_G * 0.18 ** 2 / 2, rel=1e-3)
    assert values['piping_safety_factor_min'] == 100.0 and values['probe_1'] == 0.0
    n = len(sink.loads)
    r.settings['node.load_rate'] = 0.0              # off: nothing more
    clock[0] += 100_000_000
    r.iterate()
    assert len(sink.loads) == n
    r.request('reset')
    r.iterate()
    # a reset clears the maxima: left is the load of a level after it (0.15 m configured, or
    # the 0.16 m in force from the first step after it), not the 0.18-m peak before it
    after = r.report()[2]['seawall_fx_max']
    assert after in (pytest.approx(RHO_G * 0.15 ** 2 / 2, rel=1e-3),
                     pytest.approx(RHO_G * 0.16 ** 2 / 2, rel=1e-3)), after


@pytest.fixture(scope='module')
def client():
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import DurabilityPolicy
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from sensor_msgs.msg import FluidPressure
    from std_msgs.msg import Float64
    c = nc.Client(DOMAIN)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    for topic, mtype in (('seawall_load', WrenchStamped), ('piping_safety_factor', Float64),
                         ('probe_pressure_0', FluidPressure),
                         ('probe_pressure_1', FluidPressure)):
        c.node.create_subscription(mtype, topic, c._recorder(topic), latched)
    yield c
    c.close()


def _load_is(client, eta):
    msg = client.last('seawall_load')
    return msg is not None and abs(msg.wrench.force.x - RHO_G * eta ** 2 / 2) < 1e-3 * (
        RHO_G * eta ** 2 / 2)


def test_node_publishes_records_and_logs_the_wall_load(client, tmp_path):
    bag_dir, rrd = tmp_path / 'bag', tmp_path / 'run.rrd'
    path = nc.write_params_file(tmp_path / 'seawall.yaml', SEAWALL)
    proc = nc.NodeProcess(['--config', path, '--mcap', str(bag_dir), '--rerun', str(rrd)],
                          DOMAIN, tmp_path / 'node.log')
    try:
        # before any input: the configured level (0.15 m, below the 0.2-m crest)
        # (every topic it reads below: they arrive in no fixed order)
        client.spin_until(lambda: _load_is(client, 0.15) and client.count('probe_pressure_0')
                          and client.count('probe_pressure_1')
                          and client.count('piping_safety_factor')
                          and client.count('scour_depth_stamped'), 90,
                          what='first load outputs', proc=proc)
        msg = client.last('seawall_load')
        assert msg.header.frame_id == 'isph_twin'
        assert msg.header.stamp == client.last('scour_depth_stamped').header.stamp
        assert msg.wrench.torque.y == pytest.approx(RHO_G * 0.15 ** 3 / 6, rel=1e-3)
        assert msg.wrench.force.z == 0.0 and msg.wrench.force.y == 0.0
        assert msg.wrench.torque.x == 0.0 and msg.wrench.torque.z == 0.0
        assert client.last('piping_safety_factor').data == 100.0
        for k in (0, 1):           # dry probes on the land face: the atmosphere
            p = client.last(f'probe_pressure_{k}')
            assert p.fluid_pressure == 101325.0 and p.variance == 0.0
        # a measured level: the load follows it
        tick = nc.Ticker(0.05, lambda: client.water_level(0.18))
        client.spin_until(lambda: _load_is(client, 0.18), 60, tick=tick, what='load at 0.18 m',
                          proc=proc)
        assert client.last('seawall_load').wrench.torque.y == pytest.approx(
            RHO_G * 0.18 ** 3 / 6, rel=1e-3)

        def diag_has_max():
            d = client.diagnostics()
            return d is not None and float(d[2].get('seawall_fx_max', 'nan')) > 0.9 * (
                RHO_G * 0.18 ** 2 / 2)
        client.spin_until(diag_has_max, 30, tick=tick, what='load maximum in diagnostics',
                          proc=proc)
        d = client.diagnostics()[2]
        assert float(d['seawall_fx_max']) == pytest.approx(RHO_G * 0.18 ** 2 / 2, rel=1e-3)
        assert 0.0 <= float(d['seawall_fx_max_t']) <= float(d['sim_time'])
        assert float(d['piping_safety_factor_min']) == 100.0
        assert float(d['probe_0']) == 0.0 and 'exit_gradient' in d
    finally:
        code = proc.stop(sig=signal.SIGTERM)
    assert code == 0, proc.output()[-4000:]

    problems = []
    with bagio.open_bag(str(bag_dir), warn=problems.append) as bag:
        msgs = list(bag.messages())
        types = {n: t.type for n, t in bag.topics.items()}
    assert problems == []
    assert types['/seawall_load'] == 'geometry_msgs/msg/WrenchStamped'
    assert types['/piping_safety_factor'] == 'std_msgs/msg/Float64'
    assert types['/probe_pressure_0'] == 'sensor_msgs/msg/FluidPressure'
    loads = [m.msg for m in msgs if m.topic == '/seawall_load']
    assert loads and max(m.wrench.force.x for m in loads) == pytest.approx(
        RHO_G * 0.18 ** 2 / 2, rel=1e-3)
    assert all(ros_conv.stamp_to_ns(m.header.stamp) > 0 for m in loads)

    from isph_twin.io.rerun_view import read_recording
    rec = read_recording(str(rrd))
    for name in ('seawall_fx', 'seawall_moment', 'exit_gradient', 'piping_safety_factor',
                 'probe_0'):
        assert len(rec[f'/series/{name}']['sim_time']) >= 2, name

    # the bag as a Rerun recording: the load series come from the load topics themselves
    from isph_twin.io import mcap2rrd
    mcap2rrd.convert(str(bag_dir), tmp_path / 'conv.rrd')
    conv = read_recording(str(tmp_path / 'conv.rrd'))
    stamps = [ros_conv.stamp_to_ns(m.header.stamp) * 1e-9 for m in loads]
    for name, values in (('seawall_fx', [m.wrench.force.x for m in loads]),
                         ('seawall_moment', [m.wrench.torque.y for m in loads])):
        series = conv[f'/series/{name}']
        assert np.allclose(series['sim_time'], stamps, atol=1e-9), name
        assert np.allclose(np.ravel(series['components']['Scalars:scalars']), values), name
    probe = np.ravel(conv['/series/probe_pressure_1']['components']['Scalars:scalars'])
    assert probe.size >= 2 and np.all(probe == 101325.0)          # dry: the atmosphere
    piping = np.ravel(conv['/series/piping_safety_factor']['components']['Scalars:scalars'])
    assert piping.size == sum(m.topic == '/piping_safety_factor' for m in msgs)
    assert np.all(piping == 100.0)
