"""The outputs of a run as *sinks*: an MCAP recording of inputs and outputs and a Rerun
recording, used by the offline runner (:func:`isph_twin.offline.runner.run_case`) and the
ROS 2 node alike, and :class:`GuardedSinks`, which calls them so that a failing output never
stops the model.

A sink is any object with a ``name`` and these methods, each optional; the runner calls them in
the solver's thread, and an exception in one (``Exception``, not ``KeyboardInterrupt``) is
counted and reported in the summary (``outputs.<name>.errors``, ``last_error``), never raised:
after :data:`MAX_SINK_ERRORS` of them the sink is closed and left out for the rest of the run.

- ``begin(case)``: once, after the case is built, before the first step;
- ``step(case, info, wall_s)``: after every step (``info``: the step's report; ``wall_s``:
  seconds since the stepping started);
- ``output(case, row)``: at every recorded output (``row``: the series row just recorded);
- ``end(case, row, status)``: once, after the last step (the last series row, the run status);
- ``stats()``: a dict for ``summary['outputs'][name]``;
- ``close()``: always, last (also after an error or an interrupt); must be idempotent.

MCAP (:class:`McapSink`): a rosbag2 (Jazzy) bag folder written with
:func:`isph_twin.io.record.from_params`, the run configuration in its Metadata record
``isph_twin_config``, the run's provenance in ``isph_twin_run`` and the driving bag's own
``isph_twin_bag`` record as ``isph_twin_source_bag``. At every output interval, stamped and
logged at the simulated time (so the file does not depend on the wall clock, apart from the
real-time factor in the diagnostics), the node's topics:

- ``/water_level`` (geometry_msgs/PointStamped, point.z) or ``/inflow``
  (geometry_msgs/TwistStamped, twist.linear): the driving input applied, as the node takes it;
- ``/scour_depth`` (std_msgs/Float64) and ``/scour_depth_stamped`` (geometry_msgs/PointStamped,
  point.x = x of the deepest point, point.z = the maximum depth);
- ``/bed_profile`` and ``/particles`` (sensor_msgs/PointCloud2, :mod:`isph_twin.io.ros_conv`);
  skipped at an output when nothing has moved since the last cloud (idle model: the clouds
  would be identical);
- ``/seawall_load`` (geometry_msgs/WrenchStamped, the seawall case: force x landward and z up
  [N/m], torque y = moment about the landward toe [N m/m]), ``/piping_safety_factor``
  (std_msgs/Float64, scour cases) and ``/probe_pressure_<k>`` (sensor_msgs/FluidPressure, gauge
  plus ``probes.atmosphere`` [Pa]) per point of ``probes.points``, from the recorded row;
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray; state, sim_time, step, particles,
  real_time_factor over the output interval, ppe_iterations, ppe_residual, ...), and a last
  one with the final state;
- ``/geometry`` (visualization_msgs/MarkerArray, LINE_STRIP per outline, once at t = 0).

Scour topics and clouds are latched (reliable, transient local, depth 1), as the node offers
them; inputs and diagnostics reliable, volatile, depth 10.

Rerun (:class:`RerunSink`): a :class:`isph_twin.io.rerun_view.RerunLogger` from the ``rerun.*``
parameters; the outlines once (static), then a frame offered after every step (the logger
throttles itself to ``rerun.fps`` per simulated second) with the scalars scour_depth, the drive
(water_level or inflow), real_time_factor and ppe_iterations, and at every recorded output the
load and seepage scalars of the row (:data:`LOAD_SERIES`: seawall_fx, seawall_moment,
exit_gradient, piping_safety_factor, probe_<k>).
"""

import collections
import math
import os

import numpy as np

DIAG_NAME = 'isph_twin: twin'          # the node's diagnostics name
TOPIC_OF = {'water_level': '/water_level', 'inflow': '/inflow'}
BAG_RECORD = 'isph_twin_bag'             # provenance record of this project's storm bags
SOURCE_RECORD = 'isph_twin_source_bag'
RUN_RECORD = 'isph_twin_run'
LEVELS = {'running': 'OK', 'ok': 'OK', 'interrupted': 'WARN', 'degraded': 'WARN',
          'diverged': 'ERROR', 'failed': 'ERROR'}
MAX_SINK_ERRORS = 5          # a sink that failed this often is closed and left out
# the load and seepage scalars of a row that the Rerun sink logs as series (and probe_<k>)
LOAD_SERIES = ('seawall_fx', 'seawall_moment', 'exit_gradient', 'piping_safety_factor')


def load_scalars(row):
    """The load and seepage scalars of a series row (LOAD_SERIES and the probes)."""
    return {k: float(v) for k, v in row.items()
            if (k in LOAD_SERIES or k.startswith('probe_')) and v is not None}


def probe_count(cfg):
    """The number of points of ``probes.points`` in a flat config (0 without it)."""
    from isph_twin.core.probes import parse_points
    return len(parse_points(cfg.get('probes.points', '') or ''))


# ------------------------------------------------------------------------------- guarding
class GuardedSinks:
    """Calls into the sinks, each guarded: errors are counted, never raised (see the module
    docstring)."""

    def __init__(self, sinks, echo):
        self.items = [(s, {'errors': 0, 'last_error': None, 'disabled': False})
                      for s in sinks or ()]
        self.echo = echo

    def call(self, method, *args):
        for sink, rep in self.items:
            fn = getattr(sink, method, None)
            if fn is None or rep['disabled']:
                continue
            try:
                fn(*args)
            except Exception as e:      # noqa: B902 (an output must never stop the run)
                self._failed(sink, rep, method, e)

    def _failed(self, sink, rep, method, e):
        rep['errors'] += 1
        rep['last_error'] = f'{method}: {type(e).__name__}: {e}'
        name = getattr(sink, 'name', type(sink).__name__)
        if rep['errors'] == 1:
            self.echo(f'{name} output failed ({rep["last_error"]}); the run goes on')
        if rep['errors'] >= MAX_SINK_ERRORS:
            rep['disabled'] = True
            self.echo(f'{name} output failed {rep["errors"]} times; left out for the rest of '
                      f'the run')
            self._close(sink, rep)

    def _close(self, sink, rep):
        fn = getattr(sink, 'close', None)
        if fn is None:
            return
        try:
            fn()
        except Exception as e:          # noqa: B902
            rep['errors'] += 1
            rep['last_error'] = f'close: {type(e).__name__}: {e}'

    def close(self):
        for sink, rep in self.items:
            self._close(sink, rep)

    def report(self):
        out = {}
        for sink, rep in self.items:
            name = getattr(sink, 'name', type(sink).__name__)
            doc = {}
            fn = getattr(sink, 'stats', None)
            if fn is not None:
                try:
                    doc.update(fn())
                except Exception as e:  # noqa: B902
                    rep['errors'] += 1
                    rep['last_error'] = f'stats: {type(e).__name__}: {e}'
            doc.update(rep)
            out[name] = doc
        return out


# ------------------------------------------------------------------------------------ helpers
def _particles(case):
    st = case.model.state
    return {'pos': st.pos, 'vel': st.vel, 'p': st.p, 'kind': st.kind.astype(np.uint8)}


def _drive(case):
    """(name, value) of the driving input now, or None for a case without one."""
    kind = getattr(case, 'forcing_kind', None)
    if kind is None or not hasattr(case, 'drive_value'):
        return None
    return kind, float(case.drive_value())


def _inflow_vector(case, value):
    """The inflow velocity as the node takes it: the jet points down, the crest inflow
    runs landward (+x)."""
    if case.name == 'vertical_jet':
        return 0.0, 0.0, 0.0 - value
    return value, 0.0, 0.0


def _geometry(case):
    lines = getattr(case, 'geometry_lines', None)
    if lines:
        return [(str(n), np.asarray(g, float)) for n, g in lines]
    fn = getattr(case, 'geometry', None)
    if fn is None:
        return []
    return [(f'part_{i}', np.asarray(g, float)) for i, g in enumerate(fn())]


def latched_qos():
    """What the scour topics, clouds and geometry are offered with (by the node, and in the
    recordings): reliable, transient local, keep last 1."""
    from rclpy.qos import DurabilityPolicy
    from rclpy.qos import HistoryPolicy
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def geometry_markers(geo, stamp_ns, frame_id):
    """visualization_msgs/MarkerArray, one LINE_STRIP per ``(name, (M, 2) [x, z])`` outline."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker
    from visualization_msgs.msg import MarkerArray

    from isph_twin.io import ros_conv
    out = MarkerArray()
    for i, (name, line) in enumerate(geo):
        m = Marker(header=ros_conv.header(stamp_ns, frame_id), ns=name, id=i,
                   type=Marker.LINE_STRIP, action=Marker.ADD)
        m.pose.orientation.w = 1.0
        m.scale.x = 0.02 * max(float(np.ptp(line[:, 0])), float(np.ptp(line[:, 1])), 1e-3)
        m.color.r = m.color.g = m.color.b = 0.3
        m.color.a = 1.0
        m.points = [Point(x=float(x), y=0.0, z=float(z)) for x, z in line]
        out.markers.append(m)
    return out


def case_geometry(case):
    """The outlines of a case as (name, (M, 2) array) pairs."""
    return _geometry(case)


def scene_bounds(case):
    """(x0, x1, z0, z1) around the outlines (with room above for the water), or None."""
    geo = _geometry(case)
    if not geo:
        return None
    pts = np.concatenate([g for _, g in geo])
    x0, z0 = pts.min(axis=0)
    x1, z1 = pts.max(axis=0)
    span = max(x1 - x0, z1 - z0, 1e-6)
    m = 0.03 * span
    return (float(x0 - m), float(x1 + m), float(z0 - m), float(z1 + 0.15 * span))


class _Rate:
    """Real-time factor over the last output interval (cumulative before the first one)."""

    def __init__(self):
        self.prev = None
        self.value = float('nan')

    def output(self, t, wall):
        if self.prev is not None and wall > self.prev[1]:
            self.value = (t - self.prev[0]) / (wall - self.prev[1])
        self.prev = (t, wall)

    def now(self, t, wall):
        if math.isfinite(self.value):
            return self.value
        return t / wall if wall > 0 and t > 0 else float('nan')


# ------------------------------------------------------------------------------------ MCAP
class McapSink:
    """Records inputs and outputs into a rosbag2 MCAP bag folder ``out_dir`` (see the module
    docstring). A bag already there (``metadata.yaml`` and ``<name>_N.mcap``, nothing else) is
    replaced, as the other outputs of a run are. RecordError (isph_twin.io.record) at once for a
    folder that cannot be used."""

    name = 'mcap'

    def __init__(self, cfg, out_dir, run_info=None, source_metadata=None):
        from isph_twin.io.record import from_params
        meta = {}
        if run_info:
            meta[RUN_RECORD] = {str(k): _text(v) for k, v in run_info.items()}
        if source_metadata:
            meta[SOURCE_RECORD] = {str(k): str(v) for k, v in source_metadata.items()}
        self.cfg = dict(cfg)
        self.frame_id = cfg.get('node.frame_id', 'isph_twin')
        self.rec = from_params(cfg, out_dir=out_dir, metadata=meta, overwrite=True)
        self.rate = _Rate()
        self.moved = True               # nothing recorded yet
        self.steps = 0
        self.idle_steps = 0
        self.info = None
        self.kind = None
        self.scour = False
        self.clouds_skipped = 0
        self.loads = False
        self.probes = probe_count(self.cfg)
        self.atmosphere = float(self.cfg.get('probes.atmosphere', 0.0))
        self._closed = False

    def begin(self, case):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import FluidPressure
        from geometry_msgs.msg import PointStamped
        from geometry_msgs.msg import TwistStamped
        from sensor_msgs.msg import PointCloud2
        from std_msgs.msg import Float64
        from visualization_msgs.msg import MarkerArray
        latched = latched_qos()
        self.scour = hasattr(case, 'bed')
        self.kind = getattr(case, 'forcing_kind', None) if self.scour else None
        if self.kind == 'water_level':
            self.rec.add_topic('/water_level', PointStamped, 10)
        elif self.kind == 'inflow':
            self.rec.add_topic('/inflow', TwistStamped, 10)
        if self.scour:
            self.rec.add_topic('/scour_depth', Float64, latched)
            self.rec.add_topic('/scour_depth_stamped', PointStamped, latched)
            self.rec.add_topic('/bed_profile', PointCloud2, latched)
            self.rec.add_topic('/piping_safety_factor', Float64, latched)
        self.loads = hasattr(case, 'wall_load')
        if self.loads:
            self.rec.add_topic('/seawall_load', WrenchStamped, latched)
        for k in range(self.probes):
            self.rec.add_topic(f'/probe_pressure_{k}', FluidPressure, latched)
        self.rec.add_topic('/particles', PointCloud2, latched)
        self.rec.add_topic('/diagnostics', DiagnosticArray, 10)
        geo = _geometry(case)
        if geo:
            self.rec.add_topic('/geometry', MarkerArray, latched)
            ns = _ns(case.model.state.t)
            self.rec.write('/geometry', geometry_markers(geo, ns, self.frame_id), ns)

    def step(self, case, info, wall_s):
        self.steps += 1
        if getattr(info, 'idle', False):
            self.idle_steps += 1
        else:
            self.moved = True
        self.info = info

    def output(self, case, row):
        from geometry_msgs.msg import PointStamped
        from geometry_msgs.msg import TwistStamped
        from std_msgs.msg import Float64

        from isph_twin.io import ros_conv
        t = float(row['t'])
        ns = _ns(t)
        self.rate.output(t, float(row['wall_s']))
        hdr = ros_conv.header(ns, self.frame_id)
        if self.kind == 'water_level':
            self.rec.write('/water_level',
                           PointStamped(header=hdr, point=_point(z=row['drive'])), ns)
        elif self.kind == 'inflow':
            msg = TwistStamped(header=hdr)
            vx, vy, vz = _inflow_vector(case, float(row['drive']))
            msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = vx, vy, vz
            self.rec.write('/inflow', msg, ns)
        if self.scour:
            depth = float(row['max_depth'])
            self.rec.write('/scour_depth', Float64(data=depth), ns)
            self.rec.write('/scour_depth_stamped',
                           PointStamped(header=hdr, point=_point(x=row['x_at_max'], z=depth)),
                           ns)
            self.rec.write('/piping_safety_factor',
                           Float64(data=float(row['piping_safety_factor'])), ns)
        if self.loads:
            self.rec.write('/seawall_load', ros_conv.wrench_stamped(
                hdr, row['seawall_fx'], row['seawall_fz'], row['seawall_moment']), ns)
        for k in range(self.probes):
            self.rec.write(f'/probe_pressure_{k}', ros_conv.fluid_pressure(
                hdr, row[f'probe_{k}'], self.atmosphere), ns)
        if self.moved:
            if self.scour:
                self.rec.write('/bed_profile', ros_conv.bed_profile_cloud(
                    hdr, *case.bed.profile()), ns)
            self.rec.write('/particles', ros_conv.particles_cloud(hdr, _particles(case)), ns)
            self.moved = False
        else:
            self.clouds_skipped += 1
        ok = row.get('water_checks_ok', 1.0) == 1.0
        self._diagnostics(case, row, 'running' if ok else 'degraded', hdr, ns)

    def end(self, case, row, status):
        from isph_twin.io import ros_conv
        ns = _ns(row['t'])
        self._diagnostics(case, row, status, ros_conv.header(ns, self.frame_id), ns)

    def _diagnostics(self, case, row, state, hdr, ns):
        from diagnostic_msgs.msg import DiagnosticArray

        from isph_twin.io import ros_conv
        t = float(row['t'])
        values = collections.OrderedDict([
            ('state', state),
            ('case', case.name),
            ('forcing_kind', self.kind or ''),
            ('sim_time', t),
            ('step', int(row['step'])),
            ('real_time_factor', self.rate.now(t, float(row['wall_s']))),
            ('particles', int(case.model.state.n)),
            ('steps', self.steps),
            ('idle_steps', self.idle_steps),
            ('dt', _num(row.get('dt'))),
            ('ppe_iterations', _num(row.get('ppe_iterations'))),
            ('ppe_residual', _num(row.get('ppe_residual'))),
        ])
        if self.scour:
            values['max_scour_depth'] = float(row['max_depth'])
            values['x_at_max_depth'] = float(row['x_at_max'])
        if self.kind is not None:
            values['forcing'] = float(row['drive'])
        values.update(load_scalars(row))
        level = LEVELS.get(state, 'WARN')
        arr = DiagnosticArray(header=hdr)
        arr.status = [ros_conv.diagnostic_status(DIAG_NAME, level, state, values,
                                                 hardware_id=case.name)]
        self.rec.write('/diagnostics', arr, ns)

    def stats(self):
        files = [f.path for f in self.rec.files]
        return {'dir': self.rec.bag_dir, 'files': files,
                'bytes': sum(os.path.getsize(p) for p in files if os.path.isfile(p)),
                'messages': sum(t.count for t in self.rec.topics.values()),
                'topics': {t.name: {'type': t.type, 'messages': t.count}
                           for t in self.rec.topics.values()},
                'clouds_skipped_idle': self.clouds_skipped}

    def close(self):
        if not self._closed:
            self._closed = True
            self.rec.close()


def _ns(t):
    return int(round(float(t) * 1e9))


def _point(x=0.0, y=0.0, z=0.0):
    from geometry_msgs.msg import Point
    return Point(x=float(x), y=float(y), z=float(z))


def _num(v):
    if v is None:
        return float('nan')
    return v if isinstance(v, int) else float(v)


def _text(v):
    if isinstance(v, float):
        return repr(v)
    return str(v)


# ------------------------------------------------------------------------------------ Rerun
class RerunSink:
    """Logs the run with :class:`isph_twin.io.rerun_view.RerunLogger` (``rerun.*`` parameters;
    ``path`` / ``connect`` override ``rerun.file`` / ``rerun.connect``). The file and the URL
    are checked at once (ValueError, OSError); the logger opens at ``begin``."""

    name = 'rerun'

    def __init__(self, cfg, path=None, connect=None):
        self.cfg = dict(cfg)
        self.path = path or cfg.get('rerun.file') or None
        self.connect = connect or cfg.get('rerun.connect') or None
        if self.path is None and self.connect is None:
            raise ValueError('no Rerun file or viewer given')
        if self.connect is not None:
            from isph_twin.io.rerun_view import check_url
            self.connect = check_url(self.connect, cfg.get('rerun.allow_remote', False))
        if self.path is not None:
            with open(self.path, 'wb'):
                pass
        self.lg = None
        self.rate = _Rate()
        self._closed = False

    def begin(self, case):
        from isph_twin.io.rerun_view import logger_from_config
        self.lg = logger_from_config(self.cfg, path=self.path, connect=self.connect,
                                     bounds=scene_bounds(case), dx=float(case.model.dx))
        geo = _geometry(case)
        if geo:
            self.lg.log_static([g for _, g in geo], names=[n for n, _ in geo])
        self._frame(case, None, 0.0)

    def step(self, case, info, wall_s):
        self._frame(case, info, wall_s)

    def output(self, case, row):
        self.rate.output(float(row['t']), float(row['wall_s']))
        scalars = {k: v for k, v in load_scalars(row).items() if math.isfinite(v)}
        if scalars and self.lg is not None:
            self.lg.log_scalars(float(row['t']), int(row['step']), scalars)

    def _frame(self, case, info, wall_s):
        st = case.model.state
        t = float(st.t)
        scalars = {'real_time_factor': self.rate.now(t, wall_s) if info is not None else
                   float('nan')}
        if info is not None:
            scalars['ppe_iterations'] = int(getattr(info, 'ppe_iterations', 0))
        bed = None
        if hasattr(case, 'bed'):
            scalars['scour_depth'] = float(case.bed.scour()['max_depth'])
            bed = case.bed.profile
        drive = _drive(case)
        if drive is not None:
            scalars[drive[0]] = drive[1]
        scalars = {k: v for k, v in scalars.items() if math.isfinite(v)}
        self.lg.log_frame(t, int(st.step), lambda: _particles(case), bed=bed, scalars=scalars)

    def stats(self):
        doc = {'file': self.path, 'connect': self.connect}
        if self.lg is not None:
            doc.update(self.lg.stats())
            if self.lg.last_error:
                doc['logger_error'] = str(self.lg.last_error)
        return doc

    def close(self):
        if not self._closed:
            self._closed = True
            if self.lg is not None:
                self.lg.close()
