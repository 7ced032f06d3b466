"""``isph-twin mcap2rrd BAG OUT.rrd``: a recorded run (ROS 2 MCAP) as a Rerun recording.

The recording has the live logger's entity layout and blueprint (:mod:`isph_twin.io.rerun_view`
writes it; this module only reads the bag). Topics are matched by message type and the last
part of the topic name, so a namespaced node's bag converts too:

- ``.../particles`` (sensor_msgs/PointCloud2; x, z, vx, vz, pressure, kind): a particle frame at
  its ``header.stamp``;
- ``.../bed_profile`` (PointCloud2; x, z = current bed top zb, scour_depth): the current bed;
  the initial bed is reconstructed as zb0 = z + scour_depth (``scour_depth = zb0 - zb``);
  a frame takes the latest bed stamped at or before it;
- ``.../scour_depth_stamped`` (geometry_msgs/PointStamped; point.z): ``series/scour_depth`` at
  its stamp; without it ``.../scour_depth`` (std_msgs/Float64) at the latest stamp seen (that
  message has no header);
- ``.../water_level`` (geometry_msgs/PointStamped): ``series/water_level`` = point.z;
- ``.../inflow`` (geometry_msgs/TwistStamped): ``series/inflow`` = |twist.linear|;
- ``.../diagnostics`` (diagnostic_msgs/DiagnosticArray): every numeric value as
  ``series/<key>`` (real_time_factor, ppe_iterations, ...) at its ``sim_time`` value if it has
  one, else at the header stamp; a ``step`` value sets the step timeline;
- ``.../seawall_load`` (geometry_msgs/WrenchStamped): ``series/seawall_fx`` = force.x,
  ``seawall_fz`` = force.z, ``seawall_moment`` = torque.y at its stamp (the node's load topic,
  at node.load_rate; the diagnostics' copies of these three are then left out);
- ``.../piping_safety_factor`` (std_msgs/Float64): ``series/piping_safety_factor`` at the
  latest stamp seen (no header; the diagnostics' copy is then left out);
- ``.../probe_pressure_<k>`` (sensor_msgs/FluidPressure): ``series/probe_pressure_<k>``, the
  published absolute pressure [Pa] at its stamp (the diagnostics carry the gauge value as
  ``probe_<k>``, as the live recording does);
- any visualization_msgs/MarkerArray: LINE_STRIP markers as static geometry (``ns`` names).

BAG is one ``.mcap`` file or a rosbag2 folder (its ``metadata.yaml`` lists the files in order;
without one, every ``*.mcap`` in it by name). Messages are decoded with rclpy's deserializer and
the message classes of the ROS wheels.
"""

import math
import os

import numpy as np

from isph_twin.io import ros_conv
from isph_twin.io.bagio import bag_files
from isph_twin.io.bagio import BagError
from isph_twin.io.ros_conv import message_class

TOPICS = {'particles': 'sensor_msgs/msg/PointCloud2',
          'bed_profile': 'sensor_msgs/msg/PointCloud2',
          'scour_depth': 'std_msgs/msg/Float64',
          'scour_depth_stamped': 'geometry_msgs/msg/PointStamped',
          'water_level': 'geometry_msgs/msg/PointStamped',
          'inflow': 'geometry_msgs/msg/TwistStamped',
          'diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
          'seawall_load': 'geometry_msgs/msg/WrenchStamped',
          'piping_safety_factor': 'std_msgs/msg/Float64'}
# one topic per probe: probe_pressure_0, probe_pressure_1, ...
PROBE_PREFIX = 'probe_pressure_'
PROBE_TYPE = 'sensor_msgs/msg/FluidPressure'
# the series a load topic carries, which the diagnostics then do not
_FROM_TOPIC = {'seawall_load': ('seawall_fx', 'seawall_fz', 'seawall_moment'),
               'piping_safety_factor': ('piping_safety_factor',)}
MARKERS = 'visualization_msgs/msg/MarkerArray'
LINE_STRIP = 4                      # visualization_msgs/Marker.LINE_STRIP
_TOL_NS = 1000                      # stamps this close are the same instant


def _role(topic, schema):
    """The twin quantity a channel carries, or None."""
    if schema == MARKERS:
        return 'markers'
    base = topic.rstrip('/').rsplit('/', 1)[-1]
    if TOPICS.get(base) == schema:
        return base
    if (schema == PROBE_TYPE and base.startswith(PROBE_PREFIX)
            and base[len(PROBE_PREFIX):].isdigit()):
        return 'probe_pressure'
    return None


def _channels(path):
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        try:
            summary = make_reader(f).get_summary()
        except Exception as e:
            raise BagError(f'{path}: not a readable MCAP file ({e})') from None
    if summary is None:
        raise BagError(f'{path}: MCAP file without a summary (recording cut short?)')
    out = {}
    for cid, ch in summary.channels.items():
        schema = summary.schemas.get(ch.schema_id)
        role = _role(ch.topic, schema.name if schema else '')
        if role is not None and ch.message_encoding == 'cdr':
            out[cid] = (role, schema.name, ch.topic)
    return out, summary


def _messages(path, channels, topics=None):
    """(role, topic, log_time_ns, message) in log-time order for the channels of interest."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    classes = {cid: message_class(t) for cid, (_, t, _) in channels.items()}
    wanted = sorted({topic for _, _, topic in channels.values()
                     if topics is None or topic in topics})
    with open(path, 'rb') as f:
        for _schema, ch, msg in make_reader(f).iter_messages(topics=wanted):
            if ch.id in channels:
                role, _, topic = channels[ch.id]
                yield role, topic, msg.log_time, deserialize_message(msg.data, classes[ch.id])


def particles_from_cloud(msg):
    """Particle cloud -> dict pos (N, 2) [x, z], vel (N, 2), p (N,), kind (N,) uint8."""
    rec = ros_conv.read_cloud(msg)
    names = rec.dtype.names or ()
    n = rec.shape[0]

    def col(name, default=0.0, dtype=np.float64):
        return rec[name].astype(dtype) if name in names else np.full(n, default, dtype)

    return {'pos': np.column_stack([col('x'), col('z')]),
            'vel': np.column_stack([col('vx'), col('vz')]),
            'p': col('pressure'),
            'kind': col('kind', 0, np.uint8)}


def bed_from_cloud(msg):
    """Bed cloud -> (x, zb, zb0) with zb0 = z + scour_depth (None without that field)."""
    rec = ros_conv.read_cloud(msg)
    names = rec.dtype.names or ()
    x = rec['x'].astype(np.float64)
    zb = rec['z'].astype(np.float64)
    zb0 = zb + rec['scour_depth'].astype(np.float64) if 'scour_depth' in names else None
    order = np.argsort(x, kind='stable')
    return x[order], zb[order], None if zb0 is None else zb0[order]


def estimate_dx(pos, sample=4000):
    """Particle spacing as the median nearest-neighbour distance (of a sample)."""
    from scipy.spatial import cKDTree
    pos = np.asarray(pos, float)
    if pos.shape[0] < 2:
        return None
    if pos.shape[0] > sample:
        pos = pos[np.random.default_rng(0).choice(pos.shape[0], sample, replace=False)]
    d, _ = cKDTree(pos).query(pos, k=2)
    d = d[:, 1]
    d = d[d > 0]
    return float(np.median(d)) if d.size else None


def _stamp_ns(msg):
    return ros_conv.stamp_to_ns(msg.header.stamp)


def _number(text):
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def convert(bag, out, fps=0.0, color_by='kind', dx=None, margin=0.05, log=None):
    """Write ``out`` (.rrd) from ``bag`` (an MCAP file or a rosbag2 folder); returns a summary.

    ``fps`` > 0 thins the particle frames to that rate in simulated time (0 keeps every one);
    ``dx`` sets the point radius dx/2 (default: estimated from the first cloud).
    """
    from isph_twin.io.rerun_view import RerunLogger

    files = bag_files(bag)[0]
    chans = [(f, _channels(f)[0]) for f in files]
    roles = {r for _, ch in chans for r, _, _ in ch.values()}
    if not roles:
        raise BagError(f'{bag}: none of the twin topics ({", ".join(TOPICS)}) is recorded')
    bounds = None
    if 'particles' in roles and dx is None:
        dx, bounds = _first_cloud(chans, margin)
    dx = float(dx) if dx else 0.01
    lg = RerunLogger(path=out, fps=fps, dx=dx, color_by=color_by, block=True, queue_size=8,
                     bounds=bounds, name=os.path.basename(os.path.normpath(os.fspath(bag))),
                     close_timeout=60.0)
    counts = {r: 0 for r in sorted(roles)}
    stamped_scour = 'scour_depth_stamped' in roles
    from_topics = {k for r in roles for k in _FROM_TOPIC.get(r, ())}
    state = {'t': 0, 'step': None, 'frames': 0}
    pending = [None]                 # (stamp_ns, particles)
    bed = [None]                     # (stamp_ns, (x, zb, zb0))

    def step_now():
        return state['step'] if state['step'] is not None else state['frames']

    def flush_pending():
        if pending[0] is None:
            return
        ns, parts = pending[0]
        pending[0] = None
        b = bed[0][1] if bed[0] is not None and bed[0][0] <= ns + _TOL_NS else None
        lg.log_frame(ns * 1e-9, step_now(), parts, bed=b)
        state['frames'] += 1

    def advance(ns):
        if pending[0] is not None and ns > pending[0][0] + _TOL_NS:
            flush_pending()
        state['t'] = max(state['t'], ns)

    try:
        for path, channels in chans:
            for role, topic, _log_ns, msg in _messages(path, channels):
                counts[role] += 1
                if role == 'markers':
                    _markers(lg, msg)
                elif role == 'diagnostics':
                    values = {}
                    for status in msg.status:
                        for kv in status.values:
                            v = _number(kv.value)
                            if v is not None and kv.key not in from_topics:
                                values[kv.key] = v
                    ns = _stamp_ns(msg)
                    if 'sim_time' in values:
                        ns = int(round(values.pop('sim_time') * 1e9))
                    if 'step' in values:
                        state['step'] = int(values.pop('step'))
                    advance(ns)
                    if values:
                        lg.log_scalars(ns * 1e-9, step_now(), values)
                elif role == 'scour_depth':
                    if not stamped_scour:
                        lg.log_scalars(state['t'] * 1e-9, step_now(),
                                       {'scour_depth': float(msg.data)})
                elif role == 'piping_safety_factor':
                    lg.log_scalars(state['t'] * 1e-9, step_now(),
                                   {'piping_safety_factor': float(msg.data)})
                else:
                    ns = _stamp_ns(msg)
                    advance(ns)
                    t = ns * 1e-9
                    if role == 'particles':
                        flush_pending()
                        pending[0] = (ns, particles_from_cloud(msg))
                    elif role == 'bed_profile':
                        bed[0] = (ns, bed_from_cloud(msg))
                    elif role == 'scour_depth_stamped':
                        lg.log_scalars(t, step_now(), {'scour_depth': float(msg.point.z)})
                    elif role == 'water_level':
                        lg.log_scalars(t, step_now(), {'water_level': float(msg.point.z)})
                    elif role == 'seawall_load':
                        w = msg.wrench
                        lg.log_scalars(t, step_now(), {'seawall_fx': float(w.force.x),
                                                       'seawall_fz': float(w.force.z),
                                                       'seawall_moment': float(w.torque.y)})
                    elif role == 'probe_pressure':
                        name = topic.rstrip('/').rsplit('/', 1)[-1]
                        lg.log_scalars(t, step_now(), {name: float(msg.fluid_pressure)})
                    elif role == 'inflow':
                        v = msg.twist.linear
                        lg.log_scalars(t, step_now(), {'inflow': float(
                            math.sqrt(v.x * v.x + v.y * v.y + v.z * v.z))})
        flush_pending()
    finally:
        lg.close()
    doc = {'bag': os.fspath(bag), 'files': files, 'out': os.fspath(out), 'messages': counts,
           'frames': lg.logged, 'frames_throttled': lg.throttled, 'dx': dx,
           'errors': lg.errors, 'last_error': lg.last_error}
    if log is not None:
        log(f'{bag}: {sum(counts.values())} messages, {lg.logged} particle frames -> {out}')
    return doc


def _first_cloud(chans, margin):
    """(dx, bounds) from the first non-empty particle cloud."""
    for path, channels in chans:
        ptopics = [t for r, _, t in channels.values() if r == 'particles']
        if not ptopics:
            continue
        for _, _, _, msg in _messages(path, channels, topics=ptopics):
            first = particles_from_cloud(msg)
            if first['pos'].shape[0]:
                lo, hi = first['pos'].min(axis=0), first['pos'].max(axis=0)
                pad = margin * float(max(hi - lo))
                return (estimate_dx(first['pos']),
                        (lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad))
    return None, None


def _markers(lg, msg):
    lines, names = [], []
    for m in msg.markers:
        if m.type == LINE_STRIP and len(m.points) >= 2:
            lines.append(np.array([[p.x, p.z] for p in m.points]))
            names.append(f'{m.ns}_{m.id}' if m.ns else f'marker_{m.id}')
    if lines:
        lg.log_static(lines, names=names)
