"""MCAP recording (isph_twin.io.record) and reading (isph_twin.io.bagio).

Round trips go through independent readers: the mcap library with mcap-ros2-support's decoder
(it decodes from the schema text alone, so an incomplete definition fails) and rosbags (reads
the bag folder's metadata.yaml and computes RIHS01 hashes from the definition text). Corrupt
and truncated files must give a BagError naming the file and the byte, or a warning and a skip:
never another exception.
"""

import os
import struct
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from geometry_msgs.msg import PointStamped
from geometry_msgs.msg import TwistStamped
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from sensor_msgs.msg import PointCloud2
from sensor_msgs.msg import PointField
from std_msgs.msg import Empty
from std_msgs.msg import Float64
from std_msgs.msg import String
import yaml

from isph_twin.io import bagio
from isph_twin.io import record

SEP = '=' * 80 + '\n'


def _wl(t_ns, z, frame='isph_twin'):
    m = PointStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 10**9)
    m.header.frame_id = frame
    m.point.z = z
    return m


def _inflow(t_ns, w):
    m = TwistStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 10**9)
    m.header.frame_id = 'isph_twin'
    m.twist.linear.z = w
    return m


def _diag(i):
    st = DiagnosticStatus(level=DiagnosticStatus.WARN, name='isph_twin: solver',
                          message=f'step {i}', hardware_id='sim')
    st.values = [KeyValue(key='ppe_iterations', value=str(4 + i)),
                 KeyValue(key='résidu', value='1e-5')]
    d = DiagnosticArray(status=[st, DiagnosticStatus(name='second')])
    d.header.stamp.sec = i
    return d


def _cloud(n):
    c = PointCloud2(height=1, width=n, point_step=4, row_step=4 * n, is_dense=True)
    c.fields = [PointField(name='z', offset=0, datatype=PointField.FLOAT32, count=1)]
    c.data = bytes(range(256))[:4 * n]
    return c


# ----------------------------------------------------------------------------- definitions
def test_definition_has_the_rosbag2_layout():
    """Own .msg text, then each dependency after 80 '=' and 'MSG: pkg/Type', dependencies in
    sorted order, depth first, each once (rosbag2_cpp LocalMessageDefinitionSource)."""
    enc, text = record.message_definition('geometry_msgs/msg/PointStamped')
    assert enc == 'ros2msg'
    parts = text.split('\n' + SEP)
    assert parts[0].rstrip().endswith('std_msgs/Header header\nPoint point')
    assert [p.split('\n', 1)[0] for p in parts[1:]] == [
        'MSG: geometry_msgs/Point', 'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert 'float64 z' in parts[1] and 'string frame_id' in parts[2]
    assert 'uint32 nanosec' in parts[3]
    _, arr = record.message_definition('diagnostic_msgs/msg/DiagnosticArray')
    heads = [p.split('\n', 1)[0] for p in arr.split('\n' + SEP)[1:]]
    assert heads == ['MSG: diagnostic_msgs/DiagnosticStatus', 'MSG: diagnostic_msgs/KeyValue',
                     'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    with pytest.raises(record.RecordError, match='no .msg or .idl'):
        record.message_definition('no_such_msgs/msg/Thing')


@pytest.mark.parametrize('type_name', [
    'geometry_msgs/msg/PointStamped', 'geometry_msgs/msg/TwistStamped',
    'diagnostic_msgs/msg/DiagnosticArray', 'sensor_msgs/msg/PointCloud2',
    'rosgraph_msgs/msg/Clock', 'std_msgs/msg/Float64'])
def test_definition_is_complete_and_hash_matches_an_independent_computation(type_name):
    """rosbags parses our definition text and computes the RIHS01 hash from it: equal to the
    hash we store (read from rosidl's type description)."""
    from rosbags.typesys import get_types_from_msg
    from rosbags.typesys import get_typestore
    from rosbags.typesys import Stores
    _, text = record.message_definition(type_name)
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, type_name))
    h = record.type_hash(type_name)
    assert h.startswith('RIHS01_') and len(h) == 7 + 64
    assert store.hash_rihs01(type_name) == h


def test_qos_yaml_is_what_rosbag2_writes():
    text = record.qos_yaml([record.qos_dict(QoSProfile(
        depth=3, reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))])
    doc = yaml.safe_load(text)
    assert doc == [{'history': 'keep_last', 'depth': 3, 'reliability': 'best_effort',
                    'durability': 'transient_local',
                    'deadline': {'sec': 9223372036, 'nsec': 854775807},
                    'lifespan': {'sec': 9223372036, 'nsec': 854775807},
                    'liveliness': 'automatic',
                    'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
                    'avoid_ros_namespace_conventions': False}]
    assert text.startswith('- history: keep_last\n  depth: 3\n') and not text.endswith('\n')


# ----------------------------------------------------------------------------- canonical CDR
@pytest.mark.parametrize('msg', [
    _wl(1_500_000_000, 2.5), _inflow(7, -0.74), _diag(3), _cloud(5), Imu(), Empty(),
    Clock(clock=Time(sec=4, nanosec=5)), String(data='überflutung'), Float64(data=-1.25)],
    ids=lambda m: type(m).__name__)
def test_canonical_cdr_decodes_like_rclpy(msg):
    data = record.cdr_serialize(msg)
    assert deserialize_message(data, type(msg)) == msg
    assert record.cdr_serialize(deserialize_message(data, type(msg))) == data


def test_canonical_cdr_equals_rclpy_except_padding():
    # no padding in these: the bytes must be identical
    for m in (String(data='abc'), Float64(data=3.5), Clock(clock=Time(sec=1, nanosec=2))):
        assert record.cdr_serialize(m) == serialize_message(m)
    # 'isph_twin' + NUL ends at body offset 22: two padding bytes before point.x (offset 24)
    m = _wl(0, 1.5)
    ours, theirs = record.cdr_serialize(m), serialize_message(m)
    assert len(ours) == len(theirs) == 52
    assert ours[4 + 22:4 + 24] == b'\x00\x00'
    assert ours[:26] == theirs[:26] and ours[28:] == theirs[28:]


# ----------------------------------------------------------------------------- round trip
def _record_sample(tmp_path, compression, **kw):
    cfg = {'case': 'seawall_overflow', 'solver.dx': 0.01, 'record.dir': 'out',
           'node.frame_id': 'isph_twin', 'solver.erosion': True}
    with record.Recorder(tmp_path, 'run1', compression=compression, config=cfg,
                         **kw) as rec:
        rec.add_topic('/water_level', PointStamped, qos=QoSProfile(depth=5))
        for i in range(50):
            t = 1_000_000_000 + i * 20_000_000
            rec.write('water_level', _wl(t, 0.1 + 0.001 * i), t)
            rec.write('inflow', _inflow(t, -0.01 * i), t)
            if i % 10 == 0:
                rec.write('/diagnostics', _diag(i), t)
                rec.write('particles', _cloud(3 + i // 10), t)
    return os.path.join(tmp_path, 'run1'), cfg


@pytest.mark.parametrize('compression', ['zstd', 'lz4'])
def test_round_trip_through_the_mcap_library(tmp_path, compression):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    bag, cfg = _record_sample(tmp_path, compression)
    path = os.path.join(bag, 'run1_0.mcap')
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == 'ros2'
        summary = reader.get_summary()
        stats = summary.statistics
        assert stats.message_count == 50 * 2 + 5 * 2
        assert stats.channel_count == 4 and stats.schema_count == 4
        assert all(c.compression == compression for c in summary.chunk_indexes)
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        chans = {c.topic: c for c in summary.channels.values()}
        assert set(chans) == {'/water_level', '/inflow', '/diagnostics', '/particles'}
        for c in chans.values():
            assert c.message_encoding == 'cdr'
            assert set(c.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
            assert c.metadata['topic_type_hash'].startswith('RIHS01_')
            assert yaml.safe_load(c.metadata['offered_qos_profiles'])[0]['history'] == \
                'keep_last'
        assert yaml.safe_load(chans['/water_level'].metadata['offered_qos_profiles'])[0][
            'depth'] == 5
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta['rosbag2'] == {'ROS_DISTRO': 'jazzy'}
        assert yaml.safe_load(meta['isph_twin_config']['solver.dx']) == 0.01
        assert meta['isph_twin_config']['solver.erosion'] == 'true'
        got = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            got.setdefault(channel.topic, []).append((message.log_time, decoded))
    wl = got['/water_level']
    assert len(wl) == 50 and wl[7][0] == 1_140_000_000
    assert wl[7][1].point.z == pytest.approx(0.107)
    assert wl[7][1].header.frame_id == 'isph_twin'
    assert got['/inflow'][3][1].twist.linear.z == pytest.approx(-0.03)
    d = got['/diagnostics'][2][1]
    assert d.status[0].values[1].key == 'résidu' and d.status[0].message == 'step 20'
    assert bytes(got['/particles'][1][1].data) == bytes(range(16))


def test_rerun_mcap_check_accepts_a_recording(tmp_path):
    """rerun's Rust MCAP reader (`rerun mcap check --full`) finds no structural problem and
    derives the ros2_timestamp timeline from the header stamps it decodes with our schemas."""
    import subprocess
    import sys
    rerun = os.path.join(os.path.dirname(sys.executable), 'rerun')
    # rerun-sdk is a pinned requirement: its CLI must be there
    assert os.path.isfile(rerun), f'{rerun} missing: the venv lacks rerun-sdk (requirements.txt)'
    bag, _ = _record_sample(tmp_path, 'lz4')
    proc = subprocess.run([rerun, 'mcap', 'check', '--full', os.path.join(bag, 'run1_0.mcap')],
                          capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, CI='1'))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'ros2_timestamp' in proc.stdout
    status = {ln.split()[3]: ln.split()[0] for ln in proc.stdout.splitlines()
              if len(ln.split()) >= 4 and ln.split()[3].startswith('/')}
    # /particles (PointCloud2) is decoded into points too; rerun flags its own re-chunking of
    # the decoded clouds ("unordered chunks"), which is about its data model, not the file
    assert set(status) == {'/water_level', '/inflow', '/diagnostics', '/particles'}
    assert all(status[t] == 'ok' for t in ('/water_level', '/inflow', '/diagnostics')), \
        proc.stdout


def test_round_trip_through_rosbags(tmp_path):
    """rosbags reads the folder (metadata.yaml version 9) and decodes every message."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore
    from rosbags.typesys import Stores
    bag, _ = _record_sample(tmp_path, 'zstd')
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        assert reader.message_count == 110
        conns = {c.topic: c for c in reader.connections}
        assert conns['/water_level'].msgtype == 'geometry_msgs/msg/PointStamped'
        assert conns['/water_level'].digest == record.type_hash('geometry_msgs/msg/PointStamped')
        assert conns['/water_level'].ext.offered_qos_profiles[0].depth == 5
        zs = [store.deserialize_cdr(raw, c.msgtype).point.z
              for c, t, raw in reader.messages() if c.topic == '/water_level']
    assert zs == pytest.approx([0.1 + 0.001 * i for i in range(50)])
    with open(os.path.join(bag, 'metadata.yaml'), encoding='utf-8') as f:
        info = yaml.safe_load(f)['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy' and info['relative_file_paths'] == ['run1_0.mcap']
    assert info['duration']['nanoseconds'] == 49 * 20_000_000


def test_bagio_reads_back_messages_config_and_forcing(tmp_path):
    bag, cfg = _record_sample(tmp_path, 'zstd')
    with bagio.open_bag(bag) as b:
        assert b.topics['/inflow'].type == 'geometry_msgs/msg/TwistStamped'
        assert b.topics['/inflow'].count == 50 and b.message_count == 110
        assert b.start_ns == 1_000_000_000 and b.end_ns == 1_980_000_000
        msgs = list(b.messages(topics=['inflow'], start_ns=1_100_000_000))
    assert len(msgs) == 45 and msgs[0].t_ns == 1_100_000_000
    assert bagio.read_config(bag) == cfg
    f = bagio.read_forcing(bag)
    assert f.t0_ns == 1_000_000_000 and len(f.water_level) == 50
    assert np.interp(0.03, f.water_level_t, f.water_level) == pytest.approx(0.1015)
    assert [np.interp(10.0, f.inflow_t, f.inflow[:, k]) for k in range(3)] == \
        pytest.approx([0.0, 0.0, -0.49])
    assert f.frame_ids == {'isph_twin'}


def test_recording_is_deterministic(tmp_path):
    a, _ = _record_sample(tmp_path / 'a', 'zstd', canonical_cdr=True)
    b, _ = _record_sample(tmp_path / 'b', 'zstd', canonical_cdr=True)
    for name in ('run1_0.mcap', 'metadata.yaml'):
        with open(os.path.join(a, name), 'rb') as fa, open(os.path.join(b, name), 'rb') as fb:
            assert fa.read() == fb.read(), name


def test_split_by_size_and_duration(tmp_path):
    from rosbags.rosbag2 import Reader
    with record.Recorder(tmp_path, 'by_size', chunk_size=2048, split_size=4096) as rec:
        for i in range(400):
            rec.write('water_level', _wl(i * 10**7, float(i)), i * 10**7)
    with record.Recorder(tmp_path, 'by_time', split_duration=1.0) as rec:
        for i in range(400):
            rec.write('water_level', _wl(i * 10**7, float(i)), i * 10**7)
        files_by_time = [os.path.basename(f.path) for f in rec.files]
    assert files_by_time == [f'by_time_{k}.mcap' for k in range(4)]
    for name in ('by_size', 'by_time'):
        folder = os.path.join(tmp_path, name)
        with open(os.path.join(folder, 'metadata.yaml'), encoding='utf-8') as f:
            info = yaml.safe_load(f)['rosbag2_bagfile_information']
        assert len(info['relative_file_paths']) > 1, name
        assert sum(x['message_count'] for x in info['files']) == 400
        with bagio.open_bag(folder) as b:
            zs = [m.msg.point.z for m in b.messages()]
        assert zs == [float(i) for i in range(400)], name
        with Reader(folder) as r:
            assert r.message_count == 400


def test_a_crash_loses_at_most_the_open_chunk(tmp_path):
    """Without close() (a killed process) the closed chunks are already in the file."""
    rec = record.Recorder(tmp_path, 'crash', chunk_size=1 << 20, chunk_interval=0.5)
    for i in range(130):                    # 10 ms apart: a chunk every 0.5 s of message time
        rec.write('water_level', _wl(i * 10**7, float(i)), i * 10**7)
    path = rec.files[-1].path
    with open(path, 'rb') as f:
        on_disk = f.read()                  # what a crash now would leave
    warnings = []
    b = bagio.Bag(str(tmp_path / 'crash'), warn=warnings.append)
    with open(tmp_path / 'crashed.mcap', 'wb') as f:
        f.write(on_disk)
    b.close()
    with bagio.Bag(str(tmp_path / 'crashed.mcap'), warn=warnings.append) as b:
        zs = [m.msg.point.z for m in b.messages()]
    assert zs == [float(i) for i in range(len(zs))]
    assert len(zs) >= 100                   # at most the open chunk (< 0.5 s) is missing
    assert any('without a footer' in w for w in warnings)
    rec.close()


def test_paths_stay_inside_the_configured_folder(tmp_path):
    out = tmp_path / 'out'
    out.mkdir()
    for bad in ('../escape', 'a/b', '..', '/abs', ''):
        with pytest.raises(record.RecordError):
            record.Recorder(out, bad)
    os.symlink(tmp_path, out / 'link')
    with pytest.raises(record.RecordError, match='outside'):
        record.Recorder(out, 'link')
    with record.Recorder(out, 'ok') as rec:
        rec.write('x', Float64(data=1.0), 0)
    with pytest.raises(record.RecordError, match='already holds a bag'):
        record.Recorder(out, 'ok')
    assert sorted(os.listdir(tmp_path)) == ['out']
    assert sorted(os.listdir(out / 'ok')) == ['metadata.yaml', 'ok_0.mcap']


def test_recorder_rejects_bad_use(tmp_path):
    with record.Recorder(tmp_path, 'r') as rec:
        rec.write('water_level', _wl(0, 1.0), 0)
        with pytest.raises(record.RecordError, match='recorded as'):
            rec.write('water_level', Float64(data=1.0), 1)
        with pytest.raises(record.RecordError, match='negative'):
            rec.write('water_level', _wl(0, 1.0), -5)
        with pytest.raises(record.RecordError, match='invalid topic'):
            rec.add_topic('bad topic', Float64)
    with pytest.raises(record.RecordError, match='closed'):
        rec.write('water_level', _wl(0, 1.0), 2)
    with pytest.raises(record.RecordError, match='compression'):
        record.Recorder(tmp_path, 's', compression='gzip')


def test_from_params_uses_the_record_section(tmp_path):
    from isph_twin import params
    values = params.defaults()
    values['record.dir'] = str(tmp_path)
    values['record.compression'] = 'lz4'
    with record.from_params(values, name='p') as rec:
        rec.write('water_level', _wl(0, 1.0), 0)
    assert bagio.read_config(tmp_path / 'p')['record.compression'] == 'lz4'
    values['record.dir'] = ''
    with pytest.raises(record.RecordError, match='record.dir'):
        record.from_params(values)


# ----------------------------------------------------------------------------- bad input
def _write_raw_mcap(path, channels):
    """An MCAP from the mcap library: channels = [(topic, schema name, schema encoding,
    message encoding, data)]."""
    from mcap.writer import Writer
    with open(path, 'wb') as f:
        w = Writer(f)
        w.start(profile='ros2', library='test')
        for topic, sname, senc, menc, data in channels:
            sid = w.register_schema(sname, senc, b'float64 data\n') if sname else 0
            cid = w.register_channel(topic, menc, sid)
            for i in range(3):
                w.add_message(cid, i, data, i)
        w.finish()


def test_unknown_schemas_and_encodings_are_skipped_with_a_warning(tmp_path):
    path = str(tmp_path / 'mixed.mcap')
    good = serialize_message(Float64(data=2.0))
    _write_raw_mcap(path, [
        ('/good', 'std_msgs/msg/Float64', 'ros2msg', 'cdr', good),
        ('/alien', 'alien_msgs/msg/Thing', 'ros2msg', 'cdr', good),
        ('/json', 'std_msgs/msg/Float64', 'jsonschema', 'json', b'{}'),
        ('/noschema', None, '', 'cdr', good),
        ('/garbage', 'std_msgs/msg/Float64', 'ros2msg', 'cdr', b'\x00\x01'),
    ])
    warnings = []
    with bagio.open_bag(path, warn=warnings.append) as b:
        got = [(m.topic, m.msg.data) for m in b.messages()]
    assert got == [('/good', 2.0)] * 3
    text = '\n'.join(warnings)
    assert 'alien_msgs' in text and 'jsonschema' in text and 'no schema' in text
    assert 'does not decode' in text and path in text and 'byte' in text


@pytest.mark.parametrize('compression', ['lz4', 'zstd', 'none'])
def test_chunks_of_the_mcap_writer_read_back_and_a_damaged_one_is_skipped(tmp_path,
                                                                          compression):
    """bagio reads through the mcap library: a file of mcap.writer's small chunks reads back
    whole, each chunk's messages in log-time order; a chunk damaged in the middle is skipped
    with a warning naming its byte and the chunks after it are read, from the summary and,
    without one, from a scan."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType
    from mcap.writer import Writer
    path = str(tmp_path / f'{compression}.mcap')
    with open(path, 'wb') as f:
        w = Writer(f, chunk_size=400, compression=CompressionType[compression.upper()])
        w.start(profile='ros2', library='test')
        sid = w.register_schema('std_msgs/msg/Float64', 'ros2msg', b'float64 data\n')
        cid = w.register_channel('/level', 'cdr', sid)
        w.add_metadata('isph_twin_config', {'solver.dx': '0.01'})
        for i in range(200):
            t = 10 * (i ^ 1)                    # pairs written out of time order
            w.add_message(cid, t, serialize_message(Float64(data=float(i))), t, i)
        w.finish()
    with open(path, 'rb') as f:
        data = f.read()
        f.seek(0)
        chunks = sorted(c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes)
    assert len(chunks) >= 5

    def read(p):
        warnings = []
        with bagio.open_bag(p, warn=warnings.append) as b:
            got = [(m.pos, m.t_ns, m.msg.data) for m in b.messages()]
            info = ([f.has_summary for f in b._files], b.message_count, b.metadata,
                    b.topics['/level'].type)
        return got, info, warnings

    got, info, warnings = read(path)
    assert warnings == [] and info == ([True], 200, {'isph_twin_config': {'solver.dx': '0.01'}},
                                       'std_msgs/msg/Float64')
    assert sorted(v for _, _, v in got) == [float(i) for i in range(200)]
    assert sorted({p for p, _, _ in got}) == chunks         # a message's pos is its chunk's
    by_chunk = {p: [(t, v) for q, t, v in got if q == p] for p in chunks}
    assert all([t for t, _ in ms] == sorted(t for t, _ in ms) for ms in by_chunk.values())
    assert any([v for _, v in ms] != sorted(v for _, v in ms) for ms in by_chunk.values())

    mid = chunks[len(chunks) // 2]
    end = mid + 9 + struct.unpack_from('<Q', data, mid + 1)[0]
    bad = bytearray(data)
    bad[end - 3] ^= 0xFF                        # in the chunk's (compressed) data
    want = [m for m in got if m[0] != mid]
    for name, damaged in (('bad', bad), ('bad_cut', bad[:-30])):   # -30: no footer, a scan
        p = str(tmp_path / f'{name}.mcap')
        with open(p, 'wb') as f:
            f.write(damaged)
        got2, info2, warnings2 = read(p)
        assert got2 == want, name
        assert info2[0] == [name == 'bad']
        assert any(f'{p}: chunk at byte {mid} ' in w for w in warnings2), warnings2
        assert all(p in w and 'byte' in w for w in warnings2), warnings2
        assert max(pos for pos, _, _ in got2) == chunks[-1]  # read on after the bad chunk


def test_wrong_forcing_type_is_a_clear_error(tmp_path):
    with record.Recorder(tmp_path, 'w') as rec:
        rec.write('water_level', Float64(data=1.0), 0)
    with pytest.raises(bagio.BagError, match=r'/water_level has type std_msgs/msg/Float64, '
                                             r'expected geometry_msgs/msg/PointStamped'):
        bagio.read_forcing(tmp_path / 'w')
    with record.Recorder(tmp_path, 'none') as rec:
        rec.write('other', Float64(data=1.0), 0)
    with pytest.raises(bagio.BagError, match='no /water_level or /inflow'):
        bagio.read_forcing(tmp_path / 'none')


def test_bad_folders_and_metadata(tmp_path):
    with pytest.raises(bagio.BagError, match='no such bag'):
        bagio.open_bag(tmp_path / 'missing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(bagio.BagError, match='no metadata.yaml and no .mcap'):
        bagio.open_bag(tmp_path / 'empty')
    bag, _ = _record_sample(tmp_path, 'zstd')
    meta = os.path.join(bag, 'metadata.yaml')
    with open(meta, 'w', encoding='utf-8') as f:
        f.write('rosbag2_bagfile_information: [unclosed\n')
    with pytest.raises(bagio.BagError, match=r'metadata.yaml: not valid YAML at line'):
        bagio.open_bag(bag)
    with open(meta, 'w', encoding='utf-8') as f:
        f.write('rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n')
    with pytest.raises(bagio.BagError, match='only MCAP'):
        bagio.open_bag(bag)
    with open(meta, 'w', encoding='utf-8') as f:
        f.write('rosbag2_bagfile_information:\n  relative_file_paths: [gone_0.mcap]\n')
    with pytest.raises(bagio.BagError, match='gone_0.mcap: listed in'):
        bagio.open_bag(bag)
    os.remove(meta)
    warnings = []
    with bagio.open_bag(bag, warn=warnings.append) as b:     # falls back to the .mcap files
        assert b.message_count == 110
    assert 'no metadata.yaml' in warnings[0]


def test_file_compressed_bag(tmp_path):
    """rosbag2's file compression mode: each listed file is NAME.mcap.zstd."""
    import zstandard
    bag, _ = _record_sample(tmp_path, 'none')
    src = os.path.join(bag, 'run1_0.mcap')
    with open(src, 'rb') as f, open(src + '.zstd', 'wb') as g:
        g.write(zstandard.ZstdCompressor().compress(f.read()))
    os.remove(src)
    meta = os.path.join(bag, 'metadata.yaml')
    with open(meta, encoding='utf-8') as f:
        doc = yaml.safe_load(f)
    info = doc['rosbag2_bagfile_information']
    info.update(compression_mode='file', compression_format='zstd',
                relative_file_paths=['run1_0.mcap.zstd'])
    with open(meta, 'w', encoding='utf-8') as f:
        yaml.safe_dump(doc, f)
    f = bagio.read_forcing(bag)
    assert len(f.water_level) == 50 and len(f.inflow) == 50


def _read_all(path):
    """Everything bagio does with a file; returns (messages, warnings) or raises BagError."""
    warnings = []
    with bagio.Bag(path, warn=warnings.append) as b:
        n = sum(1 for _ in b.messages())
        list(b.topics.values())
    return n, warnings


def test_truncated_files(tmp_path):
    bag, _ = _record_sample(tmp_path, 'zstd', chunk_size=1500)
    with open(os.path.join(bag, 'run1_0.mcap'), 'rb') as f:
        data = f.read()
    path = str(tmp_path / 'cut.mcap')
    data_end = data.rindex(b'\x0f\x04' + b'\x00' * 11)       # the DataEnd record
    counts = []
    t0 = time.monotonic()
    for cut in (0, 1, 7, 8, 9, 30, 100, data_end // 3, data_end // 2, data_end - 5,
                data_end + 20, len(data) - 40, len(data) - 9, len(data) - 1):
        with open(path, 'wb') as f:
            f.write(data[:cut])
        try:
            n, warnings = _read_all(path)
        except bagio.BagError as e:
            assert cut < 8 and path in str(e)
            continue
        counts.append(n)
        if cut < len(data) - 40:                # the summary is gone: the scan says where
            assert any(path in w and 'byte' in w for w in warnings), (cut, warnings)
    assert counts == sorted(counts) and counts[-1] == 110 and counts[0] == 0
    assert 0 < counts[5] < 110                  # half the data keeps its complete chunks
    assert time.monotonic() - t0 < 10


def test_byte_flips_never_raise_anything_else(tmp_path):
    """Flip bytes all over a file: BagError (bad magic) or warnings, never another exception,
    and every warning names the file and a byte position."""
    bag, _ = _record_sample(tmp_path, 'zstd', chunk_size=1500)
    with open(os.path.join(bag, 'run1_0.mcap'), 'rb') as f:
        data = f.read()
    path = str(tmp_path / 'flip.mcap')
    t0 = time.monotonic()
    seen_warning = 0
    for k, pos in enumerate(range(0, len(data), max(1, len(data) // 80))):
        bad = bytearray(data)
        bad[pos] ^= 0xFF if k % 2 else 0x5A
        if k % 3 == 0 and pos + 9 < len(bad):   # also blow up a length field now and then
            bad[pos + 1:pos + 9] = struct.pack('<Q', 1 << 40)
        with open(path, 'wb') as f:
            f.write(bad)
        try:
            n, warnings = _read_all(path)
        except bagio.BagError as e:
            assert path in str(e) and pos < 8
            continue
        assert n <= 110
        for w in warnings:
            assert path in w and ('byte' in w or 'offset' in w), w
        seen_warning += bool(warnings)
    assert seen_warning > 25
    assert time.monotonic() - t0 < 30
