"""Rerun views (isph_twin.io.rerun_view, isph_twin.io.mcap2rrd): recordings are read back with
Rerun's own reader (rerun.chunk.RrdReader) and checked for entity paths, frames on the sim_time
timeline, points per frame, scalar series, throttling, dropping without blocking, live
streaming to a local Rerun server, and the MCAP round trip. Only rerun_view imports rerun.
"""

import ast
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from isph_twin.core import geometry as geo
from isph_twin.io import rerun_view as rv

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, 'isph_twin')
DX = 0.02


def _scene(dx=DX):
    """Water block in a tank over a sand layer, a few suspended grains: [x, z], kinds."""
    water = geo.block(0.0, 0.6, 0.0, 0.3, dx)
    walls, _ = geo.tank(0.0, 0.6, -0.1, 0.4, dx, 3)
    sand = geo.block(0.0, 0.6, -0.1, 0.0, dx)
    susp = np.array([[0.3, 0.1], [0.32, 0.12], [0.34, 0.14]])
    pos = np.concatenate([water, walls, sand, susp])
    kind = np.concatenate([np.zeros(len(water)), np.ones(len(walls)), np.full(len(sand), 2),
                           np.full(len(susp), 3)]).astype(np.int8)
    return pos, kind


def _store(path):
    """{entity path: [chunks]} of the recording store, read by Rerun's reader."""
    reader = RrdReader(str(path))
    out = {}
    for chunk in reader.stream():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return reader, out


def _temporal(chunks, column):
    """(sim_time [s], values) of a component over the temporal chunks of one entity."""
    times, values = [], []
    for ch in chunks:
        if ch.is_static:
            continue
        rb = ch.to_record_batch()
        if column not in rb.schema.names:
            continue
        times.append(rb.column('sim_time').cast(pa.int64()).to_numpy() * 1e-9)
        values.extend(rb.column(column).to_pylist())
    t = np.concatenate(times) if times else np.zeros(0)
    order = np.argsort(t, kind='stable')
    return t[order], [values[i] for i in order]


def _blueprint_views(reader):
    """(class, display name) of every view in the recording's blueprint."""
    assert reader.blueprints(), 'no default blueprint in the recording'
    views = []
    for ch in reader.stream(store=reader.blueprints()[0]):
        rb = ch.to_record_batch()
        cls = [c for c in rb.schema.names if c.endswith(':class_identifier')]
        name = [c for c in rb.schema.names if c.endswith(':display_name')]
        if cls and name:
            views.append((rb.column(cls[0]).to_pylist()[-1][0],
                          rb.column(name[0]).to_pylist()[-1][0]))
    return views


# ------------------------------------------------------------------------- frames read back
def test_frames_entities_points_and_series(tmp_path):
    pos, kind = _scene()
    n_frames = 6
    path = tmp_path / 'run.rrd'
    lg = rv.RerunLogger(path=path, fps=10.0, dx=DX, queue_size=n_frames + 1)
    nozzle = np.array([[0.25, 0.5], [0.25, 0.35], [0.35, 0.35], [0.35, 0.5]])
    lg.log_static([nozzle, np.array([[-0.05, 0.4], [-0.05, -0.15]])],
                  names=['nozzle', 'left wall'])
    bed_x = np.linspace(0.0, 0.6, 31)
    bed0 = np.zeros_like(bed_x)
    for i in range(n_frames):
        k = kind.copy()
        if i >= 3:                      # the suspended grains have settled (turned bed sand)
            k[k == 3] = 2
        zb = bed0 - 0.01 * i * np.exp(-((bed_x - 0.3) / 0.05) ** 2)
        assert lg.log_frame(0.1 * i, 100 * i, {'pos': pos + [0.0, 0.001 * i], 'kind': k},
                            bed=(bed_x, zb, bed0),
                            scalars={'scour_depth': 0.01 * i, 'real_time_factor': 0.5 + i,
                                     'ppe_iterations': 5 + i})
    lg.close()
    assert (lg.logged, lg.dropped, lg.throttled, lg.errors) == (n_frames, 0, 0, 0)

    reader, ents = _store(path)
    views = _blueprint_views(reader)
    assert ('2D', 'Scene (x right, z up)') in views, views
    assert {name for kind, name in views if kind == 'TimeSeries'} >= {
        'Scour depth', 'Water level and inflow', 'Real-time factor', 'PPE iterations'}
    expected = {'/scene/particles/water', '/scene/particles/wall', '/scene/particles/bed_sand',
                '/scene/particles/suspended_sand', '/scene/bed/current', '/scene/bed/initial',
                '/scene/geometry/nozzle', '/scene/geometry/left_wall', '/series/scour_depth',
                '/series/real_time_factor', '/series/ppe_iterations', '/logger/dropped_frames'}
    assert expected <= set(ents), sorted(expected - set(ents))

    counts = {'water': int(np.sum(kind == 0)), 'wall': int(np.sum(kind == 1))}
    for name, n in counts.items():
        t, rows = _temporal(ents[f'/scene/particles/{name}'], 'Points2D:positions')
        assert np.allclose(t, 0.1 * np.arange(n_frames)), t
        assert [len(r) for r in rows] == [n] * n_frames
    t, rows = _temporal(ents['/scene/particles/suspended_sand'], 'Points2D:positions')
    assert [len(r) for r in rows] == [3, 3, 3, 0, 0, 0]     # emptied, not left standing
    t, rows = _temporal(ents['/scene/particles/bed_sand'], 'Points2D:positions')
    n_sand = int(np.sum(kind == 2))
    assert [len(r) for r in rows] == [n_sand] * 3 + [n_sand + 3] * 3

    # the scene is stored as (x, -z) so that Rerun's y-down 2-D view shows z up
    _, rows = _temporal(ents['/scene/particles/water'], 'Points2D:positions')
    water = pos[kind == 0] + [0.0, 0.001 * (n_frames - 1)]
    got = np.array(rows[-1])
    assert np.allclose(got[:, 0], water[:, 0], atol=1e-6)
    assert np.allclose(got[:, 1], -water[:, 1], atol=1e-6)

    t, vals = _temporal(ents['/series/scour_depth'], 'Scalars:scalars')
    assert np.allclose(t, 0.1 * np.arange(n_frames))
    assert np.allclose([v[0] for v in vals], 0.01 * np.arange(n_frames))
    _, vals = _temporal(ents['/series/ppe_iterations'], 'Scalars:scalars')
    assert [v[0] for v in vals] == [5.0 + i for i in range(n_frames)]

    # the package's own reader undoes the flip and sees the same
    rec = rv.read_recording(path)
    assert np.allclose(rv.frame_times(rec), 0.1 * np.arange(n_frames))
    assert np.allclose(rec['/scene/particles/water']['components']['Points2D:positions'][-1],
                       water, atol=1e-6)
    assert list(rec['/scene/particles/water']['step']) == [100 * i for i in range(n_frames)]
    strip0 = rec['/scene/bed/initial']['static']['LineStrips2D:strips'][0]
    assert np.allclose(strip0, np.column_stack([bed_x, bed0]), atol=1e-6)
    strip = rec['/scene/bed/current']['components']['LineStrips2D:strips'][-1][0]
    assert strip[:, 1].min() == pytest.approx(-0.05, abs=1e-4)
    geom = rec['/scene/geometry/nozzle']['static']['LineStrips2D:strips'][0]
    assert np.allclose(geom, nozzle, atol=1e-6)


def test_colour_by_speed_keeps_walls_grey(tmp_path):
    pos, kind = _scene()
    vel = np.zeros_like(pos)
    vel[:, 0] = pos[:, 0]                   # speed = x on [0, 0.6]
    path = tmp_path / 'speed.rrd'
    with rv.RerunLogger(path=path, fps=0.0, dx=DX, color_by='speed', speed_max=0.6) as lg:
        lg.log_frame(0.0, 0, {'pos': pos, 'vel': vel, 'kind': kind})
    rec = rv.read_recording(path)
    water = rec['/scene/particles/water']['components']
    cols = water['Points2D:colors'][0]
    x = water['Points2D:positions'][0][:, 0]
    assert cols.shape == (len(x), 4)
    assert np.array_equal(cols[:, :3], rv.colormap(x, 0.6))
    assert len({tuple(c) for c in cols}) > 10
    wall = rec['/scene/particles/wall']['components']['Points2D:colors'][0]
    assert tuple(wall[0][:3]) == rv.KIND_COLORS[1]
    assert rec['/scene/particles/water']['components']['Points2D:radii'][0][0] == \
        pytest.approx(DX / 2)


# ------------------------------------------------------------------------------- throttling
@pytest.mark.parametrize('n, spacing, fps, expected', [
    (100, 1e-3, 10.0, [0.0]),                                   # 0 ... 99 ms: one 0.1 s slot
    (1000, 1e-3, 10.0, [0.1 * k for k in range(10)]),
    (100, 1e-3, 100.0, [0.01 * k for k in range(10)]),
    (200, 7e-4, 25.0, [0.0, 0.0406, 0.0805, 0.1204]),            # first step at/after k/25
])
def test_throttling_in_simulated_time(tmp_path, n, spacing, fps, expected):
    path = tmp_path / 'thr.rrd'
    pos = np.array([[0.0, 0.0], [0.1, 0.0]])
    kind = np.zeros(2, np.uint8)
    lg = rv.RerunLogger(path=path, fps=fps, dx=DX, queue_size=64)
    for i in range(n):
        lg.log_frame(i * spacing, i, {'pos': pos, 'kind': kind}, scalars={'scour_depth': i})
    lg.close()
    assert lg.logged == len(expected) and lg.dropped == 0
    assert lg.throttled == n - len(expected)
    rec = rv.read_recording(path)
    assert np.allclose(rv.frame_times(rec), expected, atol=1e-9)
    # scalars of throttled frames still reach the series (scalar_fps 0: every sample)
    assert len(rec['/series/scour_depth']['sim_time']) == n


def test_scalar_throttling(tmp_path):
    path = tmp_path / 's.rrd'
    lg = rv.RerunLogger(path=path, dx=DX, scalar_fps=20.0)
    taken = [lg.log_scalars(i * 1e-3, i, {'water_level': 0.5 + i * 1e-3}) for i in range(500)]
    lg.close()
    assert sum(taken) == 10                 # 0, 50, ..., 450 ms
    rec = rv.read_recording(path)
    wl = rec['/series/water_level']
    assert np.allclose(wl['sim_time'], 0.05 * np.arange(10))
    assert np.allclose(wl['components']['Scalars:scalars'], 0.5 + 0.05 * np.arange(10))
    assert list(wl['step']) == [50 * k for k in range(10)]


# ------------------------------------------------------------------ dropping, never blocking
def test_full_queue_drops_and_counts_without_blocking(tmp_path):
    pos, kind = _scene(0.005)                  # ~12k particles
    path = tmp_path / 'drop.rrd'
    lg = rv.RerunLogger(path=path, fps=0.0, dx=0.005, queue_size=1)
    slow = lg._write_frame

    def slow_write(item):                      # a consumer much slower than the producer
        time.sleep(0.05)
        slow(item)
    lg._write_frame = slow_write
    assert _wait(lambda: lg.ready, 10.0)
    offered, worst = 40, 0.0
    for i in range(offered):
        t0 = time.perf_counter()
        lg.log_frame(i * 0.01, i, {'pos': pos, 'kind': kind}, scalars={'scour_depth': 0.0})
        worst = max(worst, time.perf_counter() - t0)
        time.sleep(0.005)
    lg.close()
    assert worst < 0.02, f'log_frame blocked for {worst * 1e3:.1f} ms'
    assert lg.dropped > offered // 2
    assert lg.logged + lg.dropped == offered and lg.logged >= 2
    rec = rv.read_recording(path)
    assert len(rv.frame_times(rec)) == lg.logged
    counter = rec['/logger/dropped_frames']['components']['Scalars:scalars']
    assert counter == sorted(counter) and 0 < counter[-1] <= lg.dropped


def _wait(cond, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def test_close_is_idempotent_and_safe_from_a_signal_handler(tmp_path):
    pos, kind = _scene()
    path = tmp_path / 'sig.rrd'
    lg = rv.RerunLogger(path=path, fps=0.0, dx=DX, queue_size=64)
    old = signal.signal(signal.SIGUSR1, lambda *_: lg.close())
    try:
        for i in range(5):
            lg.log_frame(i * 0.1, i, {'pos': pos, 'kind': kind})
        os.kill(os.getpid(), signal.SIGUSR1)
        assert _wait(lambda: lg.closed, 5.0)
        assert lg.log_frame(1.0, 10, {'pos': pos, 'kind': kind}) is False
        lg.close()
        lg.close()
    finally:
        signal.signal(signal.SIGUSR1, old)
    assert lg.logged == 5
    assert len(rv.frame_times(rv.read_recording(path))) == 5


def test_arguments_are_checked(tmp_path):
    with pytest.raises(ValueError, match='path'):
        rv.RerunLogger()
    with pytest.raises(ValueError, match='color_by'):
        rv.RerunLogger(path=tmp_path / 'a.rrd', color_by='temperature')
    with pytest.raises(OSError):
        rv.RerunLogger(path=tmp_path / 'no' / 'such' / 'dir.rrd')
    for url in ('rerun+http://10.1.2.3:9876/proxy', 'rerun+http://example.org:9876/proxy',
                'rerun+http://0.0.0.0:9876/proxy'):
        with pytest.raises(ValueError, match='loopback'):
            rv.RerunLogger(connect=url)
    with pytest.raises(ValueError, match='scheme'):
        rv.check_url('http://127.0.0.1:9876')
    assert rv.check_url('rerun+http://10.1.2.3:9876/proxy', allow_remote=True)
    for url in ('rerun+http://127.0.0.1:9876/proxy', 'rerun+http://localhost:1/proxy',
                'rerun+http://[::1]:9876/proxy'):
        assert rv.check_url(url) == url
    assert rv.check_url(True) == rv.DEFAULT_URL


def test_logger_from_config(tmp_path):
    from isph_twin import params
    cfg = params.defaults()
    assert rv.logger_from_config(cfg) is None
    cfg.update({'rerun.file': str(tmp_path / 'c.rrd'), 'rerun.fps': 4.0,
                'rerun.color_by': 'pressure', 'rerun.queue_size': 3, 'solver.dx': 0.005})
    lg = rv.logger_from_config(cfg)
    try:
        assert (lg.fps, lg.color_by, lg.dx, lg._frames.maxsize) == (4.0, 'pressure', 0.005, 3)
    finally:
        lg.close()


# ------------------------------------------------------------------------------ live stream
def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_streams_to_a_local_viewer_server(tmp_path):
    """`rerun --save` is Rerun's own gRPC server (bound to 127.0.0.1) writing what it gets."""
    exe = shutil.which('rerun', path=os.path.dirname(sys.executable))
    assert exe, 'the rerun executable of rerun-sdk is missing'
    port = _free_port()
    out = tmp_path / 'live.rrd'
    env = dict(os.environ, CI='true')           # no analytics
    srv = subprocess.Popen([exe, '--save', str(out), '--bind', '127.0.0.1', '--port',
                            str(port)], env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        def listening():
            with socket.socket() as s:
                return s.connect_ex(('127.0.0.1', port)) == 0
        assert _wait(listening, 20.0), 'rerun --save did not start listening'
        pos, kind = _scene()
        lg = rv.RerunLogger(connect=f'rerun+http://127.0.0.1:{port}/proxy', fps=0.0, dx=DX,
                            queue_size=8)
        for i in range(3):
            lg.log_frame(i * 0.5, i, {'pos': pos, 'kind': kind}, scalars={'inflow': 0.1 * i})
        lg.close()
        assert lg.logged == 3 and lg.errors == 0
        assert _wait(lambda: out.exists() and _frames_in(out) == 3, 10.0)
    finally:
        # the `rerun` script starts the viewer binary as its child: signal the whole group,
        # or the binary outlives the test (an orphan server per run)
        os.killpg(srv.pid, signal.SIGINT)
        try:
            srv.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(srv.pid, signal.SIGKILL)
            srv.wait()
    rec = rv.read_recording(out)
    assert np.allclose(rec['/series/inflow']['components']['Scalars:scalars'], [0.0, 0.1, 0.2])
    n = int(np.sum(kind == 0))
    assert [len(r) for r in rec['/scene/particles/water']['components']['Points2D:positions']] \
        == [n] * 3


def test_an_absent_viewer_neither_blocks_logging_nor_close(tmp_path):
    port = _free_port()                         # nothing listens there
    pos, kind = _scene()
    lg = rv.RerunLogger(connect=f'rerun+http://127.0.0.1:{port}/proxy', fps=0.0, dx=DX,
                        queue_size=2)
    worst = 0.0
    for i in range(20):
        t0 = time.perf_counter()
        lg.log_frame(i * 0.1, i, {'pos': pos, 'kind': kind})
        worst = max(worst, time.perf_counter() - t0)
    t0 = time.perf_counter()
    lg.close(timeout=1.0)
    assert time.perf_counter() - t0 < 2.0
    assert worst < 0.02 and lg.dropped >= 18


def _frames_in(path):
    try:
        return len(rv.frame_times(rv.read_recording(path)))
    except Exception:                           # still being written
        return -1


# ------------------------------------------------------------------------------- mcap2rrd
def _msgdef(type_name):
    """ros2msg schema text of ``pkg/msg/Type`` with its dependencies (rosbag2's layout)."""
    share = os.path.join(sys.prefix, 'share')
    builtin = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
               'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}

    def read(t):
        pkg, _, name = t.split('/')
        with open(os.path.join(share, pkg, 'msg', name + '.msg'), encoding='utf-8') as f:
            return f.read()

    def deps(t):
        pkg = t.split('/')[0]
        out = []
        for line in read(t).splitlines():
            line = line.split('#')[0].strip()
            if not line:
                continue
            ftype = line.split()[0].split('[')[0].split('<=')[0]
            if ftype in builtin or '=' in line.split()[1:2]:
                continue
            if '/' in ftype:
                p, n = ftype.split('/')[0], ftype.split('/')[-1]
            else:
                p, n = pkg, ftype
            out.append(f'{p}/msg/{n}')
        return out

    seen, order, todo = set(), [], deps(type_name)
    while todo:
        t = todo.pop(0)
        if t not in seen:
            seen.add(t)
            order.append(t)
            todo.extend(deps(t))
    parts = [read(type_name)]
    for t in order:
        pkg, _, name = t.split('/')
        parts.append('=' * 80 + f'\nMSG: {pkg}/{name}\n' + read(t))
    return '\n'.join(parts)


def _write_bag(path, frames, stamped_scour=False, step0=0):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Point
    from geometry_msgs.msg import PointStamped
    from geometry_msgs.msg import TwistStamped
    from mcap.writer import Writer
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64
    from visualization_msgs.msg import Marker
    from visualization_msgs.msg import MarkerArray

    from isph_twin.io import ros_conv

    types = {'/particles': 'sensor_msgs/msg/PointCloud2',
             '/bed_profile': 'sensor_msgs/msg/PointCloud2',
             '/scour_depth': 'std_msgs/msg/Float64',
             '/water_level': 'geometry_msgs/msg/PointStamped',
             '/inflow': 'geometry_msgs/msg/TwistStamped',
             '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
             '/structure': 'visualization_msgs/msg/MarkerArray'}
    if stamped_scour:
        types['/scour_depth_stamped'] = 'geometry_msgs/msg/PointStamped'
    with open(path, 'wb') as f:
        w = Writer(f)
        w.start(profile='ros2', library='test_rerun_view')
        schemas = {}
        chans = {}
        for topic, t in types.items():
            if t not in schemas:
                schemas[t] = w.register_schema(t, 'ros2msg', _msgdef(t).encode())
            chans[topic] = w.register_channel(topic, 'cdr', schemas[t])

        def put(topic, msg, ns):
            w.add_message(chans[topic], log_time=ns, data=serialize_message(msg),
                          publish_time=ns)

        marker = Marker(ns='nozzle', id=0, type=Marker.LINE_STRIP,
                        points=[Point(x=0.25, y=0.0, z=0.5), Point(x=0.25, y=0.0, z=0.35)])
        put('/structure', MarkerArray(markers=[marker]), 1)
        for i, fr in enumerate(frames):
            ns = ros_conv.seconds_to_ns(fr['t'])
            hdr = ros_conv.header(ns, 'map')
            put('/particles', ros_conv.particles_cloud(hdr, fr['particles']), ns + 10)
            put('/bed_profile', ros_conv.bed_profile_cloud(hdr, *fr['bed']), ns + 11)
            put('/scour_depth', Float64(data=fr['scour']), ns + 12)
            if stamped_scour:          # the same depth with a stamp (and x at the maximum)
                put('/scour_depth_stamped',
                    PointStamped(header=hdr, point=Point(x=0.3, z=fr['scour_stamped'])), ns + 5)
            put('/water_level', PointStamped(header=hdr, point=Point(z=fr['level'])), ns + 13)
            tw = TwistStamped(header=hdr)
            tw.twist.linear.x, tw.twist.linear.z = 0.6 * fr['inflow'], -0.8 * fr['inflow']
            put('/inflow', tw, ns + 14)
            st = ros_conv.diagnostic_status('isph_twin', 'OK', 'running',
                                            {'sim_time': fr['t'], 'step': 10 * (i + step0),
                                             'real_time_factor': fr['rtf'],
                                             'ppe_iterations': 7, 'mode': 'jet'})
            put('/diagnostics', DiagnosticArray(header=hdr, status=[st]), ns + 15)
        w.finish()


def _frames(n=5):
    pos, kind = _scene()
    rng = np.random.default_rng(1)
    bed_x = np.linspace(0.0, 0.6, 31)
    bed0 = np.zeros_like(bed_x)
    frames = []
    for i in range(n):
        vel = rng.normal(size=pos.shape)
        zb = bed0 - 0.004 * i * np.exp(-((bed_x - 0.3) / 0.05) ** 2)
        frames.append({'t': 0.25 * i, 'particles': {'pos': pos, 'vel': vel,
                                                    'p': rng.random(len(pos)), 'kind': kind},
                       'bed': (bed_x, zb, bed0), 'scour': 0.004 * i, 'level': 0.8 + 0.01 * i,
                       'inflow': 0.5 * i, 'rtf': 0.1 + 0.01 * i,
                       'scour_stamped': 0.003 * i})
    return pos, kind, bed_x, bed0, frames


def test_mcap2rrd_round_trip(tmp_path):
    from isph_twin import cli

    pos, kind, bed_x, bed0, frames = _frames()
    bag = tmp_path / 'run.mcap'
    _write_bag(bag, frames)
    out = tmp_path / 'run.rrd'
    assert cli.main(['mcap2rrd', str(bag), str(out), '--color-by', 'speed']) == 0

    reader, ents = _store(out)
    assert ('2D', 'Scene (x right, z up)') in _blueprint_views(reader)
    for name, k in (('water', 0), ('wall', 1), ('bed_sand', 2), ('suspended_sand', 3)):
        t, rows = _temporal(ents[f'/scene/particles/{name}'], 'Points2D:positions')
        assert np.allclose(t, [0.25 * i for i in range(5)], atol=1e-9)
        assert [len(r) for r in rows] == [int(np.sum(kind == k))] * 5

    rec = rv.read_recording(out)
    water = rec['/scene/particles/water']['components']['Points2D:positions'][2]
    assert np.allclose(water, pos[kind == 0], atol=1e-6)
    assert list(rec['/scene/particles/water']['step']) == [10 * i for i in range(5)]
    # initial bed reconstructed as zb0 = z + scour_depth; the current one is z
    strip0 = rec['/scene/bed/initial']['static']['LineStrips2D:strips'][0]
    assert np.allclose(strip0, np.column_stack([bed_x, bed0]), atol=1e-6)
    cur = rec['/scene/bed/current']['components']['LineStrips2D:strips'][-1][0]
    assert np.allclose(cur[:, 1], frames[-1]['bed'][1], atol=1e-6)
    series = {name: rec[f'/series/{name}'] for name in
              ('scour_depth', 'water_level', 'inflow', 'real_time_factor', 'ppe_iterations')}
    for s in series.values():
        assert np.allclose(s['sim_time'], [0.25 * i for i in range(5)], atol=1e-9)
    vals = {k: np.array(s['components']['Scalars:scalars']) for k, s in series.items()}
    assert np.allclose(vals['scour_depth'], [f['scour'] for f in frames])
    assert np.allclose(vals['water_level'], [f['level'] for f in frames])
    assert np.allclose(vals['inflow'], [f['inflow'] for f in frames])        # |linear|
    assert np.allclose(vals['real_time_factor'], [f['rtf'] for f in frames])
    assert np.allclose(vals['ppe_iterations'], 7.0)
    assert '/series/mode' not in rec and '/series/sim_time' not in rec
    geom = rec['/scene/geometry/nozzle_0']['static']['LineStrips2D:strips'][0]
    assert np.allclose(geom, [[0.25, 0.5], [0.25, 0.35]])
    radius = rec['/scene/particles/water']['components']['Points2D:radii'][0][0]
    assert radius == pytest.approx(DX / 2, rel=1e-3)      # dx estimated from the cloud
    speeds = {tuple(c) for c in
              rec['/scene/particles/water']['components']['Points2D:colors'][0]}
    assert len(speeds) > 10


def test_mcap2rrd_reads_a_split_bag_folder(tmp_path):
    from isph_twin.io import mcap2rrd

    _, kind, _, _, frames = _frames(6)
    folder = tmp_path / 'storm'
    folder.mkdir()
    _write_bag(folder / 'storm_1.mcap', frames[3:], stamped_scour=True, step0=3)
    _write_bag(folder / 'storm_0.mcap', frames[:3], stamped_scour=True)
    out = tmp_path / 'storm.rrd'
    doc = mcap2rrd.convert(folder, out, fps=4.0)     # clouds 0.25 s apart: all taken
    assert doc['files'] == [str(folder / 'storm_0.mcap'), str(folder / 'storm_1.mcap')]
    assert doc['messages']['particles'] == 6
    rec = rv.read_recording(out)
    assert np.allclose(rv.frame_times(rec), [0.0, 0.25, 0.5, 0.75, 1.0, 1.25])
    assert list(rec['/scene/particles/wall']['step']) == [10 * i for i in range(6)]
    sd = rec['/series/scour_depth']            # from the stamped topic, not the Float64
    assert np.allclose(sd['components']['Scalars:scalars'], [f['scour_stamped'] for f in frames])
    assert np.allclose(sd['sim_time'], [f['t'] for f in frames])
    thin = mcap2rrd.convert(folder, tmp_path / 'thin.rrd', fps=2.0)
    assert thin['frames'] == 3 and thin['frames_throttled'] == 3
    assert np.allclose(rv.frame_times(rv.read_recording(tmp_path / 'thin.rrd')),
                       [0.0, 0.5, 1.0])


def test_mcap2rrd_bad_input_is_a_one_line_error(tmp_path, capsys):
    from isph_twin import cli
    assert cli.main(['mcap2rrd', str(tmp_path / 'none.mcap'), str(tmp_path / 'o.rrd')]) == 2
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    assert cli.main(['mcap2rrd', str(junk), str(tmp_path / 'o.rrd')]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith('isph-twin: error:') for line in err)


# ------------------------------------------------------------------ one module owns Rerun
def _imports_rerun(path):
    with open(path, encoding='utf-8') as f:
        tree = ast.parse(f.read(), filename=path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ''] if node.level == 0 else []
        elif isinstance(node, ast.Call) and getattr(node.func, 'attr', '') == 'import_module':
            names = [a.value for a in node.args if isinstance(a, ast.Constant)]
        else:
            continue
        if any(n == 'rerun' or n.startswith(('rerun.', 'rerun_bindings')) for n in names):
            return True
    return False


def test_only_rerun_view_imports_rerun():
    found = []
    for dirpath, _, files in os.walk(PKG):
        for fn in files:
            if fn.endswith('.py') and _imports_rerun(os.path.join(dirpath, fn)):
                found.append(os.path.relpath(os.path.join(dirpath, fn), ROOT))
    assert found == [os.path.join('isph_twin', 'io', 'rerun_view.py')], found


def test_the_import_check_sees_imports(tmp_path):
    for text in ('import rerun\n', 'import rerun as rr\n', 'from rerun import chunk\n',
                 'import rerun.blueprint as rrb\n', 'def f():\n    from rerun.chunk import x\n'):
        p = tmp_path / 'm.py'
        p.write_text(text)
        assert _imports_rerun(str(p)), text
    p.write_text('import rerunner\nfrom . import rerun_view\n')
    assert not _imports_rerun(str(p))


def test_cli_and_mcap2rrd_load_rerun_lazily():
    probe = ('import sys, isph_twin.cli, isph_twin.io.mcap2rrd; '
             'print(int(any(m == "rerun" or m.startswith("rerun.") for m in sys.modules)))')
    proc = subprocess.run([sys.executable, '-c', probe], cwd=ROOT, env=os.environ.copy(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == '0'


def test_colormap_ends_and_bounds():
    c = rv.colormap([-1.0, 0.0, 0.5, 1.0, 2.0, math.nan], 1.0)
    assert c.shape == (6, 3) and c.dtype == np.uint8
    assert tuple(c[0]) == tuple(c[1]) == (68, 1, 84)
    assert tuple(c[3]) == tuple(c[4]) == (253, 231, 37)
