"""``isph-twin run CASE --bag BAG --mcap DIR --rerun FILE.rrd``: a scour case driven from a bag
without DDS, recorded into MCAP and Rerun (isph_twin.io.sinks, the runner's sinks).

Runs are short windows of the field-scale seawall (config/seawall_overflow_twin.yaml, dx = 0.3
m) driven by bags/kamaishi_2011 from 1468 s, when the sea is just over the crest. The MCAP is
read back with isph_twin.io.bagio and two independent readers (mcap_ros2, rosbags), the .rrd with
isph_twin.io.rerun_view.read_recording.
"""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from isph_twin import cli
from isph_twin.io import bagio
from isph_twin.io import ros_conv
from isph_twin.io import sinks as io_sinks
from isph_twin.offline import run_outputs
from isph_twin.offline import runner

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = [sys.executable, '-m', 'isph_twin.cli']
CONFIG = os.path.join(ROOT, 'config', 'seawall_overflow_twin.yaml')
BAG = os.path.join(ROOT, 'bags', 'kamaishi_2011')
JET_BAG = os.path.join(ROOT, 'bags', 'akashi_saito_jet')
START = 1468.0
DURATION = 2.0
WINDOW = ['--bag-start', str(START), '--duration', str(DURATION)]
TOPICS = {
    '/water_level': 'geometry_msgs/msg/PointStamped',
    '/scour_depth': 'std_msgs/msg/Float64',
    '/scour_depth_stamped': 'geometry_msgs/msg/PointStamped',
    '/bed_profile': 'sensor_msgs/msg/PointCloud2',
    '/particles': 'sensor_msgs/msg/PointCloud2',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/geometry': 'visualization_msgs/msg/MarkerArray',
    '/piping_safety_factor': 'std_msgs/msg/Float64',
    '/seawall_load': 'geometry_msgs/msg/WrenchStamped',
}


def _cli(*args, timeout=300):
    return subprocess.run([*CLI, *args], cwd=ROOT, env=os.environ.copy(), capture_output=True,
                          text=True, timeout=timeout)


def _summary(out):
    with open(os.path.join(out, 'summary.json'), encoding='utf-8') as f:
        return json.load(f)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp('recorded')
    proc = _cli('run', 'seawall_overflow', '--config', CONFIG, '--bag', BAG, *WINDOW,
                '--mcap', str(out / 'mcap'), '--rerun', str(out / 'run.rrd'),
                '--out', str(out), '--no-progress')
    return proc, out


@pytest.fixture(scope='module')
def plain(tmp_path_factory):
    """The same window in this process, without MCAP and Rerun."""
    out = tmp_path_factory.mktemp('plain')
    rc = cli.main(['run', 'seawall_overflow', '--config', CONFIG, '--bag', BAG, *WINDOW,
                   '--out', str(out), '--no-progress'])
    return rc, out


def test_bag_run_exits_0_and_records_the_forcing(recorded):
    proc, out = recorded
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'Traceback' not in proc.stderr
    s = _summary(out)
    assert s['status'] == 'ok'
    assert s['simulated_time'] >= DURATION
    f = s['forcing']
    assert f['kind'] == 'water_level' and f['topic'] == '/water_level'
    assert f['bag'] == BAG and f['bag_start'] == START
    assert f['t0_ns'] == 1299822360000000000            # 2011-03-11T05:46:00Z
    assert f['model_t0_ns'] == f['t0_ns'] + int(START * 1e9)
    assert f['scale'] == 'field (1:1)'
    assert 'Green' in f['transfer'] and 'landward ground' in f['datum']
    assert f['bag_metadata']['isph_twin_bag']['bag'] == 'kamaishi_2011'
    assert f['t_first'] <= 0.0 and f['t_last'] >= DURATION
    assert s['outputs']['mcap']['errors'] == 0
    assert s['outputs']['rerun']['errors'] == 0


def test_bag_run_is_deterministic(recorded, plain):
    """Same bag window twice (once with MCAP and Rerun on): same figures, same profile."""
    (p1, a), (rc, b) = recorded, plain
    assert p1.returncode == 0 and rc == 0
    sa, sb = _summary(a), _summary(b)
    for key in ('steps', 'simulated_time', 'particles', 'dt_min', 'dt_max',
                'ppe_iterations_mean', 'ppe_iterations_max', 'ppe_residual_max', 'final',
                'scour', 'forcing'):
        assert sa[key] == sb[key], key
    with open(a / 'profile.csv', 'rb') as fa, open(b / 'profile.csv', 'rb') as fb:
        assert fa.read() == fb.read()

    def series(d):
        with open(d / 'series.csv', newline='') as f:
            return [{k: v for k, v in r.items() if k != 'wall_s'} for r in csv.DictReader(f)]

    assert series(a) == series(b)


def test_mcap_reads_back_with_bagio(recorded):
    proc, out = recorded
    assert proc.returncode == 0, proc.stderr
    s = _summary(out)
    with bagio.Bag(str(out / 'mcap')) as bag:
        assert {k: v.type for k, v in bag.topics.items()} == TOPICS
        assert bag.topics['/particles'].qos[0]['durability'] == 'transient_local'
        assert bag.topics['/diagnostics'].qos[0]['durability'] == 'volatile'
        run = bag.metadata['isph_twin_run']
        assert run['forcing_topic'] == '/water_level' and float(run['bag_start']) == START
        assert bag.metadata['isph_twin_source_bag']['bag'] == 'kamaishi_2011'
        msgs = list(bag.messages())
    assert bagio.read_config(str(out / 'mcap')) == s['config']
    by = {}
    for m in msgs:
        by.setdefault(m.topic, []).append(m)
        if hasattr(m.msg, 'header'):                    # stamp = log time = sim time
            assert ros_conv.stamp_to_ns(m.msg.header.stamp) == m.t_ns
    assert len(by['/geometry']) == 1 and by['/geometry'][0].t_ns == 0
    names = [mk.ns for mk in by['/geometry'][0].msg.markers]
    assert names == ['seawall', 'ground']
    # the level applied is the bag's, START seconds into the record
    f = bagio.read_forcing(BAG)
    for m in by['/water_level']:
        t = m.t_ns * 1e-9
        assert m.msg.point.z == pytest.approx(np.interp(START + t, f.water_level_t,
                                                        f.water_level), abs=1e-9)
    times = [m.t_ns * 1e-9 for m in by['/water_level']]
    assert times[0] == 0.0 and times[-1] >= DURATION - 1e-9
    assert np.all(np.diff(times) > 0)
    # scour depth: the plain and stamped topics agree; the last one is the summary's
    for a, b in zip(by['/scour_depth'], by['/scour_depth_stamped']):
        assert a.t_ns == b.t_ns and a.msg.data == b.msg.point.z
    assert by['/scour_depth'][-1].msg.data == s['scour']['max_depth']
    assert by['/scour_depth_stamped'][-1].msg.point.x == s['scour']['x_at_max']
    # clouds
    parts = ros_conv.read_cloud(by['/particles'][-1].msg)
    assert [(f.name, f.datatype) for f in by['/particles'][-1].msg.fields] == [
        ('x', 7), ('y', 7), ('z', 7), ('vx', 7), ('vz', 7), ('pressure', 7), ('kind', 2)]
    assert parts.shape[0] == s['particles']
    assert np.all(parts['y'] == 0.0)
    from isph_twin.core import sph
    assert set(np.unique(parts['kind'])) <= {sph.FLUID, sph.WALL, sph.SAND, sph.SUSPENDED,
                                             sph.ROCK, sph.INLET}
    assert {sph.WALL, sph.SAND} <= set(np.unique(parts['kind']))
    bed = ros_conv.read_cloud(by['/bed_profile'][-1].msg)
    assert bed.dtype.names == ('x', 'y', 'z', 'scour_depth')
    assert float(bed['scour_depth'].max()) == pytest.approx(s['scour']['max_depth'], abs=1e-6)
    # diagnostics: one per output plus the final state
    last = by['/diagnostics'][-1].msg.status[0]
    values = ros_conv.status_values(last)
    assert values['state'] == 'ok' and ros_conv.level_name(last.level) == 'OK'
    for key in ('real_time_factor', 'sim_time', 'particles', 'ppe_iterations', 'ppe_residual'):
        assert key in values
    assert int(values['particles']) == s['particles']
    assert len(by['/diagnostics']) == len(by['/water_level']) + 1
    assert s['outputs']['mcap']['messages'] == len(msgs)


def test_mcap_decodes_with_independent_readers(recorded):
    proc, out = recorded
    assert proc.returncode == 0, proc.stderr
    from mcap_ros2.reader import read_ros2_messages
    files = _summary(out)['outputs']['mcap']['files']
    assert len(files) == 1
    seen = {}
    for m in read_ros2_messages(files[0]):
        seen[m.channel.topic] = seen.get(m.channel.topic, 0) + 1
        assert m.schema.name == TOPICS[m.channel.topic]
        assert m.ros_msg is not None
        assert m.log_time_ns == m.publish_time_ns
    total = sum(seen.values())
    assert set(seen) == set(TOPICS)

    from pathlib import Path

    from rosbags.highlevel import AnyReader
    n = 0
    with AnyReader([Path(out / 'mcap')]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
    assert n == total


def test_rrd_has_frames_and_series(recorded):
    proc, out = recorded
    assert proc.returncode == 0, proc.stderr
    from isph_twin.io.rerun_view import frame_times
    from isph_twin.io.rerun_view import read_recording
    rec = read_recording(str(out / 'run.rrd'))
    t = frame_times(rec)
    assert t.size >= 10                                 # 10 frames per simulated second
    assert t[0] == 0.0 and t[-1] >= DURATION - 0.15
    for name in ('scour_depth', 'water_level', 'real_time_factor', 'ppe_iterations'):
        assert rec[f'/series/{name}']['sim_time'].size > 0, name
    lines = rec['/scene/geometry/seawall']['static']['LineStrips2D:strips']
    assert lines[0][:, 1].max() == pytest.approx(6.0)   # crest 6 m, z up again
    assert _summary(out)['outputs']['rerun']['logged'] == t.size


def test_bag_without_the_driving_topic_warns(tmp_path, capsys):
    rc = cli.main(['run', 'seawall_overflow', '--config', CONFIG, '--bag', JET_BAG,
                   '--duration', '0.1', '--out', str(tmp_path), '--no-progress'])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert f'warning: {JET_BAG} has no /water_level samples' in err
    assert 'it has /inflow only' in err
    f = _summary(tmp_path)['forcing']
    assert f['topic'] is None and f['missing_topic'] == '/water_level'
    assert f['samples'] == 0 and 'constant input' in f['warning']


@pytest.mark.parametrize('what', ['garbage file', 'bad magic in folder', 'missing'])
def test_corrupt_bag_exits_2_naming_the_file(what, tmp_path, capsys):
    if what == 'garbage file':
        bag = tmp_path / 'bad.mcap'
        bag.write_bytes(b'this is not an MCAP file\n' * 40)
        named = str(bag)
    elif what == 'bad magic in folder':
        bag = tmp_path / 'kamaishi_2011'
        shutil.copytree(BAG, bag)
        mcap = bag / 'kamaishi_2011_0.mcap'
        data = bytearray(mcap.read_bytes())
        data[:8] = b'GARBAGE!'
        mcap.write_bytes(bytes(data))
        named = str(mcap)
    else:
        bag = tmp_path / 'no_such_bag'
        named = str(bag)
    rc = cli.main(['run', 'seawall_overflow', '--config', CONFIG, '--bag', str(bag),
                   '--out', str(tmp_path / 'out'), '--no-progress'])
    err = capsys.readouterr().err
    assert rc == 2
    assert 'Traceback' not in err
    lines = [line for line in err.splitlines() if 'error' in line]
    assert len(lines) == 1 and named in lines[0], err
    assert not (tmp_path / 'out' / 'summary.json').exists()


def test_mcap_into_the_input_bag_is_refused(tmp_path, capsys):
    bag = tmp_path / 'kamaishi_2011'
    shutil.copytree(BAG, bag)
    before = sorted(os.listdir(bag))
    rc = cli.main(['run', 'seawall_overflow', '--config', CONFIG, '--bag', str(bag),
                   '--mcap', str(bag), '--out', str(tmp_path / 'out'), '--no-progress'])
    assert rc == 2
    assert 'folder of the input bag' in capsys.readouterr().err
    assert sorted(os.listdir(bag)) == before


def test_bag_for_a_case_without_input_is_refused(capsys):
    assert cli.main(['run', 'hydrostatic', '--bag', BAG, '--no-progress']) == 2
    assert 'takes no input' in capsys.readouterr().err


def test_forcing_window_and_default_duration():
    f, end = run_outputs.forcing_from_bag(BAG, 'water_level', start=START)
    raw = bagio.read_forcing(BAG)
    assert end == pytest.approx(raw.water_level_t[-1] - START)
    d = f.describe()
    assert d['t_first'] == -3.0 and d['t_last'] == pytest.approx(end)     # 5 s samples
    assert d['samples'] == np.count_nonzero(raw.water_level_t >= START - 3.0)
    for t in (0.0, 0.7, DURATION):
        assert f.value_at(t) == pytest.approx(np.interp(START + t, raw.water_level_t,
                                                        raw.water_level))
    whole, end_all = run_outputs.forcing_from_bag(BAG, 'water_level')
    assert whole.describe()['samples'] == raw.water_level.size
    assert end_all == pytest.approx(11635.0)
    jet, jet_end = run_outputs.forcing_from_bag(JET_BAG, 'inflow')
    assert jet.kind == 'inflow' and jet_end == pytest.approx(15.5)
    assert jet.value_at(10.0) == pytest.approx((0.0, 0.0, -0.74))
    with pytest.raises(ValueError, match='past the end'):
        run_outputs.forcing_from_bag(BAG, 'water_level', start=20000.0)
    assert run_outputs.driving_kind({'case': 'vertical_jet'}) == 'inflow'
    assert run_outputs.driving_kind({'case': 'seawall_overflow',
                                     'seawall.forcing': 'inflow'}) == 'inflow'
    assert run_outputs.driving_kind({'case': 'dam_break'}) is None


class _FailingSink:
    name = 'broken'

    def __init__(self):
        self.outputs = 0
        self.closed = 0

    def output(self, case, row):
        self.outputs += 1
        raise OSError('disk full (test)')

    def close(self):
        self.closed += 1


def test_a_failing_sink_does_not_stop_the_run():
    cfg = {'case': 'hydrostatic', 'solver.dx': 0.025, 'hydrostatic.width': 0.2,
           'hydrostatic.depth': 0.2, 'output_interval': 0.005}
    sink = _FailingSink()
    s = runner.run_case(cfg, duration=0.05, progress=False, sinks=[sink])
    assert s['status'] == 'ok' and s['simulated_time'] >= 0.05
    rep = s['outputs']['broken']
    assert rep['errors'] == io_sinks.MAX_SINK_ERRORS and rep['disabled']
    assert 'disk full (test)' in rep['last_error']
    assert sink.outputs == io_sinks.MAX_SINK_ERRORS       # left out after that
    assert sink.closed >= 1


def test_stop_callable_ends_the_run_as_interrupted():
    cfg = {'case': 'hydrostatic', 'solver.dx': 0.025, 'hydrostatic.width': 0.2,
           'hydrostatic.depth': 0.2}
    calls = []

    def stop():
        calls.append(1)
        return 'SIGTERM' if len(calls) > 3 else None

    s = runner.run_case(cfg, duration=10.0, progress=False, stop=stop)
    assert s['status'] == 'interrupted' and 'SIGTERM' in s['message']
    assert s['steps'] == 3


def test_sigterm_closes_mcap_and_rrd(tmp_path):
    """SIGTERM mid-run: exit 130, summary written, both recordings complete and readable."""
    out = tmp_path / 'run'
    proc = subprocess.Popen(
        [*CLI, 'run', 'seawall_overflow', '--config', CONFIG, '--bag', BAG,
         '--bag-start', str(START), '--duration', '60', '--mcap', str(out / 'mcap'),
         '--rerun', str(out / 'run.rrd'), '--out', str(out), '--no-progress'],
        cwd=ROOT, env=os.environ.copy(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    try:
        deadline = time.monotonic() + 120
        series = out / 'series.csv'
        while time.monotonic() < deadline and proc.poll() is None:
            if series.is_file() and series.read_text().count('\n') >= 3:     # t >= 1 s
                break
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stderr
    assert 'Traceback' not in stderr
    assert 'SIGTERM' in stderr
    s = _summary(out)
    assert s['status'] == 'interrupted' and 'SIGTERM' in s['message']
    assert 1.0 <= s['simulated_time'] < 60.0 and s['steps'] >= 1
    from mcap.reader import make_reader
    with open(s['outputs']['mcap']['files'][0], 'rb') as f:
        summary = make_reader(f).get_summary()          # footer and summary written
    assert summary is not None and summary.statistics.message_count > 0
    with bagio.Bag(str(out / 'mcap')) as bag:
        diags = [m for m in bag.messages(topics=['/diagnostics'])]
    assert ros_conv.status_values(diags[-1].msg.status[0])['state'] == 'interrupted'
    from isph_twin.io.rerun_view import frame_times
    from isph_twin.io.rerun_view import read_recording
    t = frame_times(read_recording(str(out / 'run.rrd')))
    assert t.size > 0 and t[-1] <= s['simulated_time'] + 1e-9


def test_vertical_jet_from_the_jet_bag_records_inflow(tmp_path):
    """The jet is driven by /inflow (twist.linear.z = -w); the MCAP records it as applied."""
    rc = cli.main(['run', 'vertical_jet', '--config',
                   os.path.join(ROOT, 'config', 'vertical_jet_twin.yaml'), '--bag', JET_BAG,
                   '--duration', '0.3', '--mcap', str(tmp_path / 'mcap'), '--out',
                   str(tmp_path), '--no-progress'])
    assert rc == 0
    s = _summary(tmp_path)
    assert s['forcing']['topic'] == '/inflow' and s['forcing']['kind'] == 'inflow'
    f = bagio.read_forcing(JET_BAG)
    with bagio.Bag(str(tmp_path / 'mcap')) as bag:
        assert bag.topics['/inflow'].type == 'geometry_msgs/msg/TwistStamped'
        assert '/water_level' not in bag.topics
        inflow = list(bag.messages(topics=['/inflow']))
    assert len(inflow) >= 2
    for m in inflow:
        v = m.msg.twist.linear
        w = np.interp(m.t_ns * 1e-9, f.inflow_t, f.inflow[:, 2])
        assert (v.x, v.y) == (0.0, 0.0) and v.z == pytest.approx(w, abs=1e-8)


def test_a_refused_input_is_a_warning_and_the_previous_one_stays():
    from isph_twin import params
    from isph_twin.twin.forcing import ForcingSeries
    cfg = params.load_config(CONFIG)
    bad = ForcingSeries.from_record('water_level', [0.0, 10.0], [150.0, 150.0])  # beyond 100 m
    s = runner.run_case(cfg, duration=0.1, progress=False, forcing=bad)
    assert s['status'] == 'ok'
    kinds = s['warnings']['by_kind']
    refused = [k for k in kinds if 'refused' in k and 'water level' in k]
    assert refused and kinds[refused[0]] >= s['steps']
    assert s['final']['drive'] == cfg['seawall.water_level']          # the config's level stays


@pytest.mark.parametrize('args, expected', [
    (['--rerun-connect', 'rerun+http://192.0.2.1:9876/proxy'], 'not a loopback address'),
    (['--bag-start', '10'], '--bag-start needs --bag'),
    (['--bag', BAG, '--bag-start', '1e6'], 'past the end'),
])
def test_bad_run_options_exit_2(args, expected, tmp_path, capsys):
    rc = cli.main(['run', 'seawall_overflow', '--config', CONFIG, *args,
                   '--out', str(tmp_path), '--no-progress'])
    err = capsys.readouterr().err
    assert rc == 2 and expected in err and 'Traceback' not in err
    assert not (tmp_path / 'summary.json').exists()


@pytest.mark.parametrize('enabled', [True, False])
def test_offline_scour_run_steps_through_the_supervisor(monkeypatch, enabled):
    """One stepping loop: the offline runner steps a scour case through its Twin and, by
    default, the supervisor the node uses. A step that diverges once is rolled back and
    retried (status ok, one rollback, a 'fault' warning); with supervisor.enabled false the
    same fault ends the run as diverged."""
    from isph_twin import params
    from isph_twin.core.solver import ISPH
    from isph_twin.core.solver import SimulationDiverged
    real = ISPH.step
    calls = {'n': 0}

    def step(self, dt=None):
        calls['n'] += 1
        if calls['n'] == 2:
            raise SimulationDiverged('injected: velocity blew up', kind='nonfinite')
        return real(self, dt)

    monkeypatch.setattr(ISPH, 'step', step)
    cfg = params.load_config(CONFIG)
    cfg['supervisor.enabled'] = enabled
    s = runner.run_case(cfg, duration=0.1, progress=False)
    if enabled:
        assert s['status'] == 'ok', s['message']
        assert s['supervisor']['rollbacks'] == 1 and s['supervisor']['faults_nonfinite'] == 1
        assert any('fault nonfinite' in k for k in s['warnings']['by_kind'])
        assert s['simulated_time'] >= 0.1
    else:
        assert s['status'] == 'diverged' and 'injected' in s['message']
        assert 'supervisor' not in s
