"""Conversions between numpy arrays and ROS 2 messages, free of node state.

- message types: ``pkg/msg/Type`` names split and resolved to their rclpy classes (the bag
  reader, the recorder, replay and mcap2rrd share these);
- times: ``builtin_interfaces/Time`` <-> integer nanoseconds (the only time unit at message
  boundaries);
- ``sensor_msgs/PointCloud2``: packing named numpy columns into one little/big-endian record per
  point (fields 4-byte aligned), and reading a cloud back into a numpy structured array from its
  own ``fields`` description (any layout, not only ours);
- the twin's two clouds: ``particles`` (x, y = 0, z, vx, vz, pressure as float32, kind as uint8)
  and ``bed_profile`` (x, y = 0, z, scour_depth as float32);
- the seawall load as ``geometry_msgs/WrenchStamped`` (force x, z per metre of wall, torque y =
  the moment about the frame's origin, the landward toe) and a probe as
  ``sensor_msgs/FluidPressure``;
- ``diagnostic_msgs/DiagnosticStatus`` from a level name and a dict of values (the level field is
  ``bytes`` in rclpy: ``b'\\x01'`` is WARN).

Used by the node and reusable by recorders and converters. Imports message packages only (no
rclpy node machinery).
"""

import array
import importlib
import math
import re
import sys

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
import numpy as np
from sensor_msgs.msg import PointCloud2
from sensor_msgs.msg import PointField
from std_msgs.msg import Header

NS_PER_S = 1_000_000_000
_ROS_NAME = '[a-zA-Z][a-zA-Z0-9_]*'
_TYPE2 = re.compile(f'^({_ROS_NAME})/({_ROS_NAME})$')
_TYPE3 = re.compile(f'^({_ROS_NAME})/({_ROS_NAME})/({_ROS_NAME})$')


# ----------------------------------------------------------------------------- message types
def split_type(type_name):
    """``pkg/msg/Type`` or ``pkg/Type`` -> (pkg, namespace, Type); ValueError otherwise."""
    m = _TYPE3.match(type_name)
    if m:
        return m.group(1), m.group(2), m.group(3)
    m = _TYPE2.match(type_name)
    if m:
        return m.group(1), 'msg', m.group(2)
    raise ValueError(f'not a ROS message type name: {type_name!r}')


def message_class(type_name):
    """The rclpy message class of ``type_name``; LookupError if its package is not installed."""
    try:
        pkg, ns, name = split_type(type_name)
    except ValueError as e:
        raise LookupError(str(e)) from None
    try:
        module = importlib.import_module(f'{pkg}.{ns}')
    except ImportError:
        raise LookupError(f'no Python package for message type {type_name}') from None
    cls = getattr(module, name, None)
    if cls is None or not hasattr(cls, 'SLOT_TYPES'):
        raise LookupError(f'{pkg}.{ns} has no message {name} ({type_name})')
    return cls


# PointField datatype codes <-> numpy scalar types (sensor_msgs/PointField)
_DATATYPES = {
    PointField.INT8: np.int8, PointField.UINT8: np.uint8,
    PointField.INT16: np.int16, PointField.UINT16: np.uint16,
    PointField.INT32: np.int32, PointField.UINT32: np.uint32,
    PointField.FLOAT32: np.float32, PointField.FLOAT64: np.float64,
}
_CODES = {np.dtype(t): code for code, t in _DATATYPES.items()}

PARTICLE_FIELDS = (('x', np.float32), ('y', np.float32), ('z', np.float32),
                   ('vx', np.float32), ('vz', np.float32), ('pressure', np.float32),
                   ('kind', np.uint8))
BED_FIELDS = (('x', np.float32), ('y', np.float32), ('z', np.float32),
              ('scour_depth', np.float32))

LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR, 'STALE': DiagnosticStatus.STALE}


# ------------------------------------------------------------------------------------- time
def stamp_to_ns(stamp):
    """builtin_interfaces/Time -> int nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns):
    """int nanoseconds -> builtin_interfaces/Time (nanosec in [0, 1e9), sec may be negative)."""
    ns = int(ns)
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def seconds_to_ns(t):
    """Seconds (float) -> int nanoseconds, rounded."""
    return int(round(float(t) * NS_PER_S))


def header(stamp_ns, frame_id):
    return Header(stamp=ns_to_stamp(stamp_ns), frame_id=frame_id)


# ------------------------------------------------------------------------------- PointCloud2
def cloud_dtype(fields, align=4):
    """numpy structured dtype for ``fields`` = ((name, numpy type), ...): packed in order, the
    record padded to a multiple of ``align`` bytes (PCL/RViz style), native byte order."""
    names, formats, offsets = [], [], []
    off = 0
    for name, t in fields:
        t = np.dtype(t)
        if t not in _CODES:
            raise ValueError(f'field {name!r}: no PointField type for {t}')
        names.append(name)
        formats.append(t)
        offsets.append(off)
        off += t.itemsize
    itemsize = -(-off // align) * align
    return np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                     'itemsize': itemsize})


def make_cloud(hdr, fields, columns):
    """PointCloud2 (height 1, dense) from ``fields`` = ((name, numpy type), ...) and
    ``columns`` = {name: 1-D array}; every column must have the same length."""
    dt = cloud_dtype(fields)
    n = None
    for name, _ in fields:
        col = np.asarray(columns[name])
        if col.ndim != 1:
            raise ValueError(f'column {name!r} must be 1-D, got shape {col.shape}')
        if n is None:
            n = col.shape[0]
        elif col.shape[0] != n:
            raise ValueError(f'column {name!r} has {col.shape[0]} values, expected {n}')
    n = n or 0
    rec = np.zeros(n, dtype=dt)
    for name, _ in fields:
        rec[name] = columns[name]
    msg = PointCloud2()
    msg.header = hdr
    msg.height = 1
    msg.width = n
    msg.fields = [PointField(name=name, offset=dt.fields[name][1],
                             datatype=_CODES[dt.fields[name][0]], count=1)
                  for name, _ in fields]
    msg.is_bigendian = sys.byteorder == 'big'
    msg.point_step = dt.itemsize
    msg.row_step = dt.itemsize * n
    msg.is_dense = True
    msg.data = array.array('B', rec.tobytes())
    return msg


def read_cloud(msg):
    """PointCloud2 -> numpy structured array (height * width records) built from the message's
    own field list, offsets, point_step and byte order. Raises ValueError on a malformed
    cloud."""
    order = '>' if msg.is_bigendian else '<'
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.datatype not in _DATATYPES:
            raise ValueError(f'field {f.name!r}: unknown PointField datatype {f.datatype}')
        t = np.dtype(_DATATYPES[f.datatype]).newbyteorder(order)
        if f.count != 1:
            t = np.dtype((t, (f.count,)))
        names.append(f.name)
        formats.append(t)
        offsets.append(f.offset)
    n = msg.height * msg.width
    if msg.point_step == 0 and n:
        raise ValueError('point_step is 0')
    dt = np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                   'itemsize': msg.point_step})
    if msg.row_step != msg.point_step * msg.width:
        raise ValueError(f'row_step {msg.row_step} != point_step * width '
                         f'{msg.point_step * msg.width}')
    buf = msg.data
    if isinstance(buf, list):
        buf = bytes(buf)
    if len(buf) != msg.row_step * msg.height:
        raise ValueError(f'data has {len(buf)} bytes, expected {msg.row_step * msg.height}')
    return np.frombuffer(buf, dtype=dt, count=n)


def particles_cloud(hdr, particles, decimation=1):
    """The ``particles`` cloud from Twin.particles(): every ``decimation``-th particle, x and z
    from pos (y = 0 in the model plane), vx, vz, pressure (float32) and kind (uint8)."""
    if decimation < 1:
        raise ValueError(f'decimation must be >= 1, got {decimation}')
    sl = slice(None, None, int(decimation))
    pos = np.asarray(particles['pos'])[sl]
    vel = np.asarray(particles['vel'])[sl]
    cols = {'x': pos[:, 0], 'y': np.zeros(pos.shape[0]), 'z': pos[:, 1],
            'vx': vel[:, 0], 'vz': vel[:, 1], 'pressure': np.asarray(particles['p'])[sl],
            'kind': np.asarray(particles['kind'])[sl]}
    return make_cloud(hdr, PARTICLE_FIELDS, cols)


def bed_profile_cloud(hdr, x, zb, zb0):
    """The ``bed_profile`` cloud from Twin.bed_profile(): one point per bed column at
    (x, 0, current bed top zb) with scour_depth = zb0 - zb (positive where eroded, negative where
    sand was deposited)."""
    x = np.asarray(x, dtype=np.float64)
    zb = np.asarray(zb, dtype=np.float64)
    zb0 = np.asarray(zb0, dtype=np.float64)
    cols = {'x': x, 'y': np.zeros(x.shape[0]), 'z': zb, 'scour_depth': zb0 - zb}
    return make_cloud(hdr, BED_FIELDS, cols)


def cloud_bytes(n_points, fields=PARTICLE_FIELDS):
    """Size of the data of a cloud of ``n_points`` points with ``fields``."""
    return int(n_points) * cloud_dtype(fields).itemsize


# ------------------------------------------------------------------------------- diagnostics
def wrench_stamped(hdr, fx, fz, moment):
    """geometry_msgs/WrenchStamped of a load per metre of structure in the model plane: force
    (fx, 0, fz) [N/m], torque (0, moment, 0) [N m/m]. In the model frame (x landward, z up,
    y = z cross x, REP-103 right-handed) a positive torque about +y turns z towards x: the
    structure's top towards +x, the landward overturning of the seawall about its landward
    toe (the frame's origin)."""
    from geometry_msgs.msg import WrenchStamped
    msg = WrenchStamped(header=hdr)
    msg.wrench.force.x, msg.wrench.force.z = float(fx), float(fz)
    msg.wrench.torque.y = float(moment)
    return msg


def fluid_pressure(hdr, gauge, atmosphere, variance=0.0):
    """sensor_msgs/FluidPressure: ``gauge`` [Pa] plus ``atmosphere`` [Pa] (the message holds
    absolute pressure; atmosphere 0 publishes gauge); variance 0 means unknown."""
    from sensor_msgs.msg import FluidPressure
    return FluidPressure(header=hdr, fluid_pressure=float(gauge) + float(atmosphere),
                         variance=float(variance))


def _text(v):
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return str(v)


def diagnostic_status(name, level, message, values, hardware_id=''):
    """DiagnosticStatus with ``level`` one of 'OK', 'WARN', 'ERROR', 'STALE' and ``values`` a
    dict (insertion order kept; floats written with repr so they read back exactly)."""
    if level not in LEVELS:
        raise ValueError(f'level must be one of {list(LEVELS)}, got {level!r}')
    return DiagnosticStatus(level=LEVELS[level], name=name, message=message,
                            hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=_text(v))
                                    for k, v in values.items()])


def status_values(status):
    """DiagnosticStatus -> {key: value string}."""
    return {kv.key: kv.value for kv in status.values}


def level_name(level):
    """The bytes level of a DiagnosticStatus -> 'OK', 'WARN', 'ERROR' or 'STALE'."""
    for k, v in LEVELS.items():
        if v == level:
            return k
    raise ValueError(f'unknown diagnostic level {level!r}')
