"""``isph-twin replay``: into a subscriber in another process over DDS (spacing, /clock for
use_sim_time, --topics, --remap), Ctrl-C, bags written by independent writers (rosbags,
mcap-ros2-support), and bad files through the command line (no traceback, no hang).

DDS on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) with test-unique ROS_DOMAIN_IDs
(71-73); every wait has a deadline.
"""

import json
import os
import select
import signal
import statistics
import subprocess
import sys
import time

from geometry_msgs.msg import PointStamped
from geometry_msgs.msg import TwistStamped
import pytest
from std_msgs.msg import Float64

from isph_twin import cli
from isph_twin.io import bagio
from isph_twin.io import record
from isph_twin.ros import replay

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
LISTENER = os.path.join(HERE, 'replay_listener.py')
SPACING_NS = 40_000_000         # bag spacing of the DDS test
RATE = 2.0
N = 60


def _env(domain, tmp_path):
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_LOG_DIR=str(tmp_path / 'ros_log'), PYTHONUNBUFFERED='1')
    return env


def _cli(args, env, timeout=30):
    return subprocess.run([sys.executable, '-m', 'isph_twin.cli', *args], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _bag(tmp_path, name='b', t0=5_000_000_000, n=N):
    with record.Recorder(tmp_path, name) as rec:
        for i in range(n):
            t = t0 + i * SPACING_NS
            m = PointStamped()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t, 10**9)
            m.header.frame_id = 'isph_twin'
            m.point.z = 0.01 * i
            rec.write('water_level', m, t)
            w = TwistStamped()
            w.header.stamp = m.header.stamp
            rec.write('inflow', w, t)
    return str(tmp_path / name)


def _wait_line(proc, text, deadline):
    """Read proc.stdout lines until one contains ``text``; False at the deadline."""
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.1)
        if ready:
            line = proc.stdout.readline()
            if text in line:
                return True
            if not line and proc.poll() is not None:
                return False
    return False


def test_replay_into_a_node_over_dds(tmp_path):
    """The listener (use_sim_time) gets every message at the recorded spacing / rate, its
    clock follows /clock, the filtered topic stays silent, the remap applies."""
    bag = _bag(tmp_path)
    env = _env(71, tmp_path)
    out = str(tmp_path / 'rx.json')
    listener = subprocess.Popen(
        [sys.executable, LISTENER, out, '/sea_level', str(N), '25', '--sim-time',
         '--absent', '/inflow'], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    try:
        assert _wait_line(listener, 'ready', time.monotonic() + 20), listener.stderr.read()
        rep = _cli(['replay', bag, '--rate', str(RATE), '--clock', '100', '--topics',
                    'water_level', '--remap', '/water_level:=/sea_level',
                    '--wait-subscribers', '15', '--delay', '0.3'], env)
        assert rep.returncode == 0, rep.stderr
        assert f'published {N} messages' in rep.stderr and 'Traceback' not in rep.stderr
        assert listener.wait(timeout=30) == 0, listener.stderr.read()
    finally:
        if listener.poll() is None:
            listener.kill()
            listener.wait()
    with open(out, encoding='utf-8') as f:
        doc = json.load(f)
    rx = doc['received']
    assert [r[1] for r in rx] == [5_000_000_000 + i * SPACING_NS for i in range(N)]
    assert doc['absent'] == 0 and doc['clock'] > N
    # spacing: receive intervals against the recorded ones divided by the rate
    want = SPACING_NS / RATE
    span_err = abs((rx[-1][0] - rx[0][0]) - (N - 1) * want) / ((N - 1) * want)
    errs = [abs((b[0] - a[0]) - want) / want for a, b in zip(rx, rx[1:])]
    med = statistics.median(errs)
    p90 = sorted(errs)[int(0.9 * len(errs))]
    print(f'\nreplay spacing at rate {RATE:g} ({want / 1e6:g} ms): span error '
          f'{100 * span_err:.2f} %, per-interval error median {100 * med:.1f} %, 90th '
          f'percentile {100 * p90:.1f} %')
    assert span_err < 0.05, (span_err, med, p90)
    assert med < 0.25, (span_err, med, p90)
    # use_sim_time: the node clock is bag time (not wall time) and near each stamp
    lag = [abs(r[2] - r[1]) for r in rx]
    near = sum(x <= 2 * SPACING_NS for x in lag)
    assert all(4_000_000_000 < r[2] < 8_000_000_000 for r in rx[1:])
    assert near >= 0.8 * N, sorted(lag)[-10:]


def test_ctrl_c_stops_cleanly(tmp_path):
    env = _env(72, tmp_path)
    proc = subprocess.Popen([sys.executable, '-m', 'isph_twin.cli', 'replay',
                             os.path.join(ROOT, 'bags', 'akashi_saito_jet'), '--loop',
                             '--clock'], env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        line = ''
        while time.monotonic() < deadline and 'replaying' not in line:
            ready, _, _ = select.select([proc.stderr], [], [], 0.1)
            if ready:
                line = proc.stderr.readline()
        assert 'replaying' in line
        time.sleep(0.8)             # let it get into the publishing loop
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert 'Traceback' not in err and '(stopped)' in err


def test_shutdown_between_the_check_and_a_publish_is_a_stop(tmp_path, monkeypatch):
    """Ctrl-C can shut rclpy down after the player's last check and before its next publish;
    rcl then refuses the publish (RCLError "publisher's context is invalid", seen in CI under
    load). The replay reports a stop, as for any other Ctrl-C, and raises nothing. Made
    deterministic here: the wait before the second message shuts the context down and says
    go on. And an error while the context is still up is not swallowed."""
    import rclpy
    monkeypatch.setenv('ROS_DOMAIN_ID', '74')
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('ROS_LOG_DIR', str(tmp_path / 'ros_log'))
    bag = _bag(tmp_path, n=5)
    wait = replay.Player._wait
    calls = []

    def shut_down_then_go_on(self, target_ns, wall0, t0):
        calls.append(target_ns)
        if len(calls) == 2:
            rclpy.shutdown(context=self.node.context)
            return True
        return wait(self, target_ns, wall0, t0)

    monkeypatch.setattr(replay.Player, '_wait', shut_down_then_go_on)
    lines = []
    published, stopped = replay.replay(bag, rate=50.0, clock=100.0, log=lines.append)
    assert stopped and published == 1 and len(calls) == 2, (published, stopped, calls)
    assert lines[-1] == 'published 1 messages (stopped)'

    def fail(self, target_ns, wall0, t0):
        raise RuntimeError('a real fault')

    monkeypatch.setattr(replay.Player, '_wait', fail)
    with pytest.raises(RuntimeError, match='a real fault'):
        replay.replay(bag, rate=50.0, log=lines.append)
    assert not rclpy.ok()


def _rosbags_bag(tmp_path):
    """A bag from rosbags' writer (an independent rosbag2 implementation), MCAP storage."""
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import get_typestore
    from rosbags.typesys import Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    PS = store.types['geometry_msgs/msg/PointStamped']
    Header = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    Point = store.types['geometry_msgs/msg/Point']
    path = tmp_path / 'rosbags_bag'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/water_level', PS.__msgtype__, typestore=store)
        for i in range(20):
            t = 1_000_000_000 + i * 10_000_000
            msg = PS(header=Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9),
                                   frame_id='isph_twin'), point=Point(x=0.0, y=0.0, z=0.5 * i))
            w.write(conn, t, store.serialize_cdr(msg, PS.__msgtype__))
    return str(path)


def _mcap_ros2_file(tmp_path):
    """A single .mcap from mcap-ros2-support's writer (no metadata.yaml, no QoS)."""
    from mcap_ros2.writer import Writer
    _, text = record.message_definition('geometry_msgs/msg/TwistStamped')
    path = str(tmp_path / 'mcap_ros2.mcap')
    with open(path, 'wb') as f:
        w = Writer(f)
        schema = w.register_msgdef('geometry_msgs/msg/TwistStamped', text)
        for i in range(10):
            t = i * 100_000_000
            w.write_message('/inflow', schema, {
                'header': {'stamp': {'sec': 0, 'nanosec': t}, 'frame_id': 'isph_twin'},
                'twist': {'linear': {'x': 0.0, 'y': 0.0, 'z': -0.1 * i},
                          'angular': {'x': 0.0, 'y': 0.0, 'z': 0.0}}}, log_time=t)
        w.finish()
    return path


def test_bags_from_independent_writers(tmp_path):
    bag = _rosbags_bag(tmp_path)
    f = bagio.read_forcing(bag)
    assert list(f.water_level) == [0.5 * i for i in range(20)]
    assert f.water_level_t[-1] == pytest.approx(0.19)
    with bagio.open_bag(bag) as b:
        assert b.topics['/water_level'].qos == []           # rosbags stores none here
        plan = replay.Plan(b, rate=3.0)
        assert plan.count == 20 and plan.span_s == pytest.approx(0.19)
    single = _mcap_ros2_file(tmp_path)
    g = bagio.read_forcing(single)
    assert g.inflow[:, 2] == pytest.approx([-0.1 * i for i in range(10)])
    rep = _cli(['replay', bag, '--rate', '20'], _env(73, tmp_path))
    assert rep.returncode == 0 and 'published 20 messages' in rep.stderr, rep.stderr


def test_bad_files_through_the_command_line(tmp_path):
    env = _env(73, tmp_path)
    bag = _bag(tmp_path, n=400)
    path = os.path.join(bag, 'b_0.mcap')
    with open(path, 'rb') as f:
        data = f.read()
    cut = str(tmp_path / 'cut.mcap')
    with open(cut, 'wb') as f:
        f.write(data[:len(data) // 3])
    junk = str(tmp_path / 'junk.mcap')
    with open(junk, 'wb') as f:
        f.write(b'\x89MCAQ' + data[5:200])
    t0 = time.monotonic()
    rep = _cli(['replay', cut, '--rate', '1000'], env)
    assert rep.returncode == 0, rep.stderr
    assert f'warning: {cut}:' in rep.stderr and 'byte' in rep.stderr
    assert 'Traceback' not in rep.stderr
    rep = _cli(['replay', junk], env)
    assert rep.returncode == 2 and f'{junk}: not an MCAP file' in rep.stderr
    assert 'Traceback' not in rep.stderr
    assert time.monotonic() - t0 < 20


def test_replay_rejects_bad_requests(tmp_path, capsys):
    bag = _bag(tmp_path, n=5)
    with record.Recorder(tmp_path, 'wrong') as rec:
        rec.write('water_level', Float64(data=1.0), 0)
    cases = [
        (['--rate', '0'], '--rate must be > 0'),
        (['--start', '99'], 'past the end'),
        (['--duration', '-1'], '--duration must be > 0'),
        (['--remap', 'nothing'], 'FROM:=TO'),
        (['--remap', '/a:=bad name'], 'invalid topic name'),
        (['--topics', '/nope'], 'nothing to replay'),
        (['--topics', 'inflow', '--remap', '/inflow:=/water_level'],
         'must be geometry_msgs/msg/PointStamped'),
    ]
    for extra, text in cases:
        capsys.readouterr()
        assert cli.main(['replay', bag, *extra]) == 2, extra
        assert text in capsys.readouterr().err, extra
    assert cli.main(['replay', str(tmp_path / 'wrong')]) == 2
    err = capsys.readouterr().err
    assert 'has type std_msgs/msg/Float64, but /water_level must be' in err
    assert 'Traceback' not in err
