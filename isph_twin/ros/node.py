"""ROS 2 node ``isph_twin``: the digital twin in near real time.

Water level (``water_level``, geometry_msgs/PointStamped, point.z [m] above the model datum) or
inflow (``inflow``, geometry_msgs/TwistStamped, twist.linear [m/s]) drive a
:class:`isph_twin.twin.twin.Twin`; the case decides which (``Twin.forcing_kind``), the other input
is checked and recorded but not applied (one warning). Out: ``scour_depth`` (std_msgs/Float64,
reliable, transient local), its stamped companion ``scour_depth_stamped``
(geometry_msgs/PointStamped: point.x = where the scour is deepest, point.z = the maximum scour
depth, a positive depth below the initial bed, not an elevation), ``bed_profile`` and
``particles`` (sensor_msgs/PointCloud2, see :mod:`isph_twin.io.ros_conv`; reliable, transient
local: a late subscriber gets the last good cloud) and ``/diagnostics``. Loads and seepage
(issue 16; at most ``node.load_rate`` per second, reliable, transient local):
``seawall_load`` (geometry_msgs/WrenchStamped, seawall case only: wrench.force.x [N per metre
of wall, landward +], force.z [N/m, up +], torque.y [N m/m], the moment about the landward toe,
which is the frame's origin, landward overturning +; see
:func:`isph_twin.io.ros_conv.wrench_stamped`), ``piping_safety_factor`` (std_msgs/Float64,
i_c / i_exit, capped at 100: :mod:`isph_twin.core.loads`) and one ``probe_pressure_<k>``
(sensor_msgs/FluidPressure, gauge pressure plus ``probes.atmosphere`` [Pa], variance 0 =
unknown) per point of ``probes.points``. Services ``~/reset``
(std_srvs/Trigger) and ``~/pause`` (std_srvs/SetBool). Every parameter of
:data:`isph_twin.params.PARAMS` is a ROS parameter; the ``node.*`` ones can change live, the
model ones are read-only.

Time. The inputs' ``header.stamp`` define the input time axis (node clock: system time, or
``/clock`` with ``use_sim_time``). The first accepted sample of the driving input fixes the
origin t0: model time t corresponds to input time t0 + t, and every output header carries that
stamp, the simulated time its data belong to. The forcing applied at model time t is the
linear interpolation of the samples at t0 + t, held before the first and after the newest one.
With ``node.pacing`` = realtime the model may advance to the newest stamp plus the clock time
since that sample arrived (so it keeps going, on held forcing, when samples stop); input: to
the newest stamp only; free: as fast as it can. A step starts only when it will end by that
target (judged by the previous time step), so the model trails the input time by less than one
step and never stamps an output ahead of it.

QoS. Inputs: best effort, keep last ``node.input_queue`` (matches reliable and best-effort
publishers; only the newest forcing matters). scour_depth, scour_depth_stamped, bed_profile,
particles and the load topics: reliable, transient local, depth 1. /diagnostics: reliable,
depth 10, on the steady clock (it keeps coming when /clock stalls); its header, like every
output header, carries the simulated time.

Threads. Subscriptions, services, parameter and diagnostics callbacks run on the executor and never
block: a sample passes the cheap checks (finite, frame, stamp order and skew) there and goes into a
bounded drop-oldest inbox; a worker thread (the rclpy-free :class:`isph_twin.ros.driver.Runner`, to
which this node hands its messages) owns the Twin, drains the inbox between steps (the Twin's own
range check, then the forcing series), steps, and publishes at the configured wall-clock rates.
When the solver is slower than the input clock the lag grows, diagnostics turn WARN, and the model
catches up when the flow allows (idle steps are cheap). Faults. With ``supervisor.enabled``
(default) the worker steps through :class:`isph_twin.twin.supervisor.Supervisor`: a bad step (non-
finite state, particles out of bounds, PPE not converged, CFL violation, any exception) is rolled
back to the last good snapshot and retried with a reduced time step (diagnostics WARN,
"recovering", while the step is reduced); after ``supervisor.max_retries`` failed retries in a row
the model stops (state ``error``, diagnostics ERROR), the last good state is published again and
stays latched, and ``~/reset`` starts it again. The supervisor's counters are in the diagnostics as
``supervisor.*``. Without the supervisor a diverged model (``SimulationDiverged``) stops the same
way (state ``diverged``).

Checkpoints and outputs (all read-only parameters). ``checkpoint.dir``: the worker writes a
checkpoint every ``checkpoint.every`` wall-clock seconds while the supervisor is OK, and one at
shutdown; ``checkpoint.resume`` (a file, or a folder: its newest) starts from one: model time
t_ckpt is then the first driving stamp, and ``~/reset`` still goes to the initial state.
``record.dir``: an MCAP bag of every input as received (log time: receive time) and every
output as published, diagnostics included (log time: publish time; :class:`NodeRecording`).
``rerun.file`` / ``rerun.connect``: frames from the worker through
:class:`isph_twin.io.sinks.RerunSink` (never blocks; drops frames when behind). An
output that fails is counted (diagnostics ``mcap.errors``, ``rerun.errors``) and closed after 5
failures; it never stops the node. SIGINT/SIGTERM (:class:`isph_twin.io.shutdown.GracefulExit` in
the main thread) end the spin loop; the worker finishes its step and writes its checkpoint,
then the MCAP (summary, footer, metadata.yaml) and the .rrd are closed.

``~/reset`` and ``~/pause`` answer at once; the worker applies them between steps (after the
step in progress). A reset returns the model to its initial state, publishes it, and makes
model time 0 the current input time (the newest sample is held until the next); a pause
survives a reset; on resume the paused time is not caught up (the origin moves by the pause).
"""

import math
import os
import sys
import threading
import traceback

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from geometry_msgs.msg import TwistStamped
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock import ClockType
import rclpy.exceptions
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64
from std_srvs.srv import SetBool
from std_srvs.srv import Trigger

from isph_twin import params
from isph_twin.io import ros_conv
from isph_twin.io.ros_conv import NS_PER_S
from isph_twin.io.ros_conv import seconds_to_ns
from isph_twin.params import ConfigError
from isph_twin.ros.driver import check_cloud_rate
from isph_twin.ros.driver import check_frame_id
from isph_twin.ros.driver import DIAG_NAME
from isph_twin.ros.driver import InputGate
from isph_twin.ros.driver import is_live
from isph_twin.ros.driver import make_checkpointer
from isph_twin.ros.driver import node_settings
from isph_twin.ros.driver import NodeRecording
from isph_twin.ros.driver import resume_path
from isph_twin.ros.driver import Runner
from isph_twin.twin.forcing import InputRejected
from isph_twin.twin.supervisor import from_config as make_supervisor


# ------------------------------------------------------------------------------ ROS side
_ROS_TYPE = {bool: 'a bool', int: 'an integer', float: 'a double', str: 'a string'}


def _descriptor(p, read_only):
    from rcl_interfaces.msg import FloatingPointRange
    from rcl_interfaces.msg import IntegerRange
    from rcl_interfaces.msg import ParameterDescriptor
    from rcl_interfaces.msg import ParameterType
    types = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
    d = ParameterDescriptor(name=p.name, type=types[p.type],
                            description=f'{p.description} [{p.unit}]', read_only=read_only)
    if p.choices:
        d.additional_constraints = 'one of: ' + ', '.join(p.choices)
    if p.type is float and (p.lo is not None or p.hi is not None):
        lo = -math.inf if p.lo is None else float(p.lo)
        hi = math.inf if p.hi is None else float(p.hi)
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    elif p.type is int and (p.lo is not None or p.hi is not None):
        lo = -2 ** 63 if p.lo is None else int(p.lo)
        hi = 2 ** 63 - 1 if p.hi is None else int(p.hi)
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    return d


class TwinNode(Node):
    """The isph_twin node (see the module docstring)."""

    def __init__(self, twin_factory=None):
        super().__init__(params.NODE_NAME)
        cfg = self._declare_parameters()
        self.settings = node_settings(cfg)
        if twin_factory is None:
            from isph_twin.twin.twin import Twin as twin_factory
        try:
            self.tw = twin_factory(cfg)
        except ValueError as e:
            raise ConfigError(f'cannot build the twin: {e}') from None
        self._gate = InputGate()
        log = self.get_logger()
        from isph_twin.twin.checkpoint import CheckpointError
        from isph_twin.io.shutdown import GracefulExit
        # outputs to close at shutdown, after the worker stopped (reverse order)
        self.closers = GracefulExit(signals=())
        self.resumed = None
        try:
            if cfg['checkpoint.resume']:
                from isph_twin.twin.checkpoint import restore_into
                path = resume_path(cfg['checkpoint.resume'])
                meta = restore_into(self.tw, path)
                self.resumed = {'path': os.path.realpath(path), 't': meta['t'],
                                'step': meta['step']}
                log.info(f'resumed from {path}: t = {meta["t"]:.4f} s, step '
                         f'{meta["step"]}')
            sup = make_supervisor(self.tw, cfg)
            ck = make_checkpointer(self.tw, cfg, sup)
        except (CheckpointError, ValueError) as e:
            raise ConfigError(str(e)) from None
        clock = self._clock_ns
        self.recording = None
        self.outputs = self._make_outputs(cfg, clock)
        self.runner = Runner(self.tw, self.settings, clock, self, log, supervisor=sup,
                             checkpointer=ck, outputs=self.outputs,
                             checkpoint_on_exit=cfg['checkpoint.on_exit'])
        try:
            check_cloud_rate(self.runner.n_particles, self.settings)
        except ValueError as e:
            self.closers.close()
            raise ConfigError(str(e)) from None

        latched = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        inputs = QoSProfile(depth=self.settings['node.input_queue'],
                            history=HistoryPolicy.KEEP_LAST,
                            reliability=ReliabilityPolicy.BEST_EFFORT,
                            durability=DurabilityPolicy.VOLATILE)
        self._pub_scour = self.create_publisher(Float64, 'scour_depth', latched)
        self._pub_scour_st = self.create_publisher(PointStamped, 'scour_depth_stamped',
                                                   latched)
        self._pub_bed = self.create_publisher(PointCloud2, 'bed_profile', latched)
        self._pub_parts = self.create_publisher(PointCloud2, 'particles', latched)
        self._pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # loads and seepage (issue 16): the wall load where the case has one, the piping
        # safety factor of every scour case, one FluidPressure topic per probe
        self._atmosphere = cfg['probes.atmosphere']
        self._pub_load = None
        if hasattr(self.tw.case, 'wall_load'):
            self._pub_load = self.create_publisher(WrenchStamped, 'seawall_load', latched)
        self._pub_fs = self.create_publisher(Float64, 'piping_safety_factor', latched)
        self._pub_probes = [self.create_publisher(FluidPressure, f'probe_pressure_{k}', latched)
                            for k in range(len(self.tw.probe_points))]
        self._sub_level = self.create_subscription(PointStamped, 'water_level',
                                                   self._on_water_level, inputs)
        self._sub_inflow = self.create_subscription(TwistStamped, 'inflow',
                                                    self._on_inflow, inputs)
        if self.recording is not None:
            try:
                pubs = [(self._pub_scour, latched), (self._pub_scour_st, latched),
                        (self._pub_bed, latched), (self._pub_parts, latched),
                        (self._pub_diag, 10), (self._pub_fs, latched)]
                pubs += [(p, latched) for p in self._pub_probes]
                if self._pub_load is not None:
                    pubs.append((self._pub_load, latched))
                for pub, qos in pubs:
                    self.recording.add_topic(pub.topic_name, pub.msg_type, qos)
                # inputs: what the bags and `isph-twin replay` offer (reliable, depth 10)
                self.recording.add_topic(self._sub_level.topic_name, PointStamped, 10)
                self.recording.add_topic(self._sub_inflow.topic_name, TwistStamped, 10)
            except Exception as e:     # noqa: B902 (RecordError, a missing .msg file)
                self.closers.close()
                raise ConfigError(f'record.dir: {e}') from None
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/pause', self._on_pause)
        # diagnostics run on the steady clock: they keep coming when /clock stalls
        self._diag_timer = self.create_timer(1.0 / self.settings['node.diagnostics_rate'],
                                             self._on_diagnostics,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self._worker = threading.Thread(target=self.runner.run, name='isph_twin_solver',
                                        daemon=True)
        self.context.on_shutdown(self.runner.stop)     # SIGINT/SIGTERM stop the worker
        log.info(f'case {cfg["case"]}: {self.runner.n_particles} particles, driven by '
                 f'{self.runner.kind}; pacing {self.settings["node.pacing"]}; frame '
                 f'{self.settings["node.frame_id"]!r}'
                 + ('' if sup is None else f'; supervised (max_retries '
                    f'{sup.max_retries})')
                 + ('' if ck is None else f'; checkpoints every {ck.every_s:g} s into '
                    f'{ck.dir}')
                 + ('' if self.recording is None else f'; recording into '
                    f'{self.recording.rec.bag_dir}'))

    def _clock_ns(self):
        return self.get_clock().now().nanoseconds

    def _make_outputs(self, cfg, clock):
        """The MCAP record (record.dir) and the Rerun logger (rerun.file, rerun.connect)
        behind one guarded caller (an output that fails is counted and, after 5
        failures, closed; it never stops the node), or None."""
        from isph_twin.io.record import RecordError
        from isph_twin.io.sinks import GuardedSinks
        items = []
        try:
            if cfg['rerun.file'] or cfg['rerun.connect']:
                from isph_twin.io.sinks import RerunSink
                items.append(RerunSink(cfg))
            if cfg['record.dir']:
                from isph_twin import __version__
                info = {'case': cfg['case'], 'isph_twin_version': __version__,
                        'source': 'isph_twin node',
                        'log_time': 'inputs: receive time, outputs: publish time (node '
                        'clock)',
                        'stamps': 'outputs: the simulated time on the input time axis '
                        '(model time 0 = the first driving sample, or the resumed time)'}
                if self.resumed:
                    info['resumed_from'] = self.resumed['path']
                self.recording = NodeRecording(cfg, cfg['record.dir'], clock, info)
                items.append(self.recording)
        except (RecordError, ValueError, OSError) as e:
            for it in items:
                it.close()
            name = 'record.dir' if isinstance(e, RecordError) else 'rerun'
            raise ConfigError(f'{name}: {e}') from None
        if not items:
            return None
        out = GuardedSinks(items, self.get_logger().warning)
        self.closers.add(out)
        return out

    # -------------------------------------------------------------- parameters
    def _declare_parameters(self):
        # rclpy keeps the command-line and file overrides here (no public accessor)
        overrides = getattr(self, '_parameter_overrides', None) or {}
        for p in params.PARAMS.values():
            try:
                self.declare_parameter(p.name, p.default,
                                       _descriptor(p, read_only=not is_live(p.name)))
            except rclpy.exceptions.InvalidParameterTypeException:
                given = overrides[p.name].value if p.name in overrides else '?'
                raise ConfigError(f'{p.name}: {given!r} is {_ROS_TYPE.get(type(given))}, '
                                  f'the parameter is {_ROS_TYPE[p.type]}'
                                  + (' (write 2.0, not 2)' if p.type is float else '')
                                  ) from None
            except rclpy.exceptions.InvalidParameterValueException as e:
                reason = str(e)
                if p.name in overrides:
                    try:
                        p.validate(overrides[p.name].value)
                    except ValueError as v:
                        reason = str(v)
                raise ConfigError(reason if p.name in reason else f'{p.name}: {reason}'
                                  ) from None
        cfg = {n: self.get_parameter(n).value for n in params.PARAMS}
        try:
            cfg = params.validate(cfg)
            check_frame_id(cfg['node.frame_id'])
        except ValueError as e:
            raise ConfigError(str(e)) from None
        # rclpy ignores overrides of undeclared names: a typo would go unnoticed
        unknown = sorted(n for n in overrides if not self.has_parameter(n))
        for n in unknown:
            self.get_logger().warning(f'parameter {n!r} is not declared by this node and '
                                      f'is ignored (see isph-twin params)')
        return cfg

    def _on_set_parameters(self, plist):
        new = dict(self.settings)
        for p in plist:
            if p.name not in params.PARAMS:
                continue
            if not is_live(p.name):
                return SetParametersResult(
                    successful=False,
                    reason=f'{p.name} is read-only while the node runs (restart with the '
                    f'new value)')
            try:
                new[p.name] = params.PARAMS[p.name].validate(p.value)
                if p.name == 'node.frame_id':
                    check_frame_id(new[p.name])
            except ValueError as e:
                return SetParametersResult(successful=False, reason=str(e))
        try:
            check_cloud_rate(self.runner.n_particles, new)
        except ValueError as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, plist):
        new = dict(self.settings)
        for p in plist:
            if p.name in params.PARAMS and is_live(p.name):
                new[p.name] = params.PARAMS[p.name].validate(p.value)
        old_rate = self.settings['node.diagnostics_rate']
        self.settings = new
        self.runner.settings = new
        if new['node.diagnostics_rate'] != old_rate:
            self._diag_timer.timer_period_ns = int(NS_PER_S / new['node.diagnostics_rate'])
            self._diag_timer.reset()

    # -------------------------------------------------------------- inputs
    def _on_water_level(self, msg):
        self._record_input(self._sub_level, msg)
        self._on_input('water_level', msg.header, (msg.point.z,))

    def _on_inflow(self, msg):
        self._record_input(self._sub_inflow, msg)
        v = msg.twist.linear
        self._on_input('inflow', msg.header, (v.x, v.y, v.z))

    def _record_input(self, sub, msg):
        if self.recording is not None:
            self.outputs.call('message', sub.topic_name, msg, self._clock_ns())

    def _on_input(self, kind, hdr, values):
        now = self.get_clock().now().nanoseconds
        stamp = ros_conv.stamp_to_ns(hdr.stamp)
        s = self.settings
        try:
            self._gate.check(kind, stamp, hdr.frame_id, values, s['node.frame_id'], now,
                             seconds_to_ns(s['node.max_future_stamp']))
        except InputRejected as e:
            self.runner.reject(kind, e)
            return
        self.runner.offer(kind, stamp, values, now)

    # -------------------------------------------------------------- services
    def _on_reset(self, request, response):
        self.runner.request('reset')
        response.success = True
        response.message = (f'reset requested at sim time {self.runner.sim_t:.4f} s '
                            f'(state {self.runner.state}); it takes effect after the '
                            f'step in progress')
        return response

    def _on_pause(self, request, response):
        state = self.runner.state
        if request.data:
            self.runner.request('pause')
            response.message = ('already paused' if state == 'paused' else
                                f'pausing at sim time {self.runner.sim_t:.4f} s '
                                f'(after the step in progress)')
        else:
            self.runner.request('resume')
            response.message = ('resuming' if state == 'paused' else
                                f'not paused (state {state})')
        response.success = True
        return response

    # -------------------------------------------------------------- outputs (worker)
    def _publish(self, pub, msg):
        try:
            pub.publish(msg)
        except Exception:     # noqa: B902
            if self.context.ok():
                raise
            # the context was shut down before the worker stopped: drop it
            return
        if self.recording is not None:
            self.outputs.call('message', pub.topic_name, msg, self._clock_ns())

    def _header(self, stamp_ns):
        return ros_conv.header(stamp_ns, self.settings['node.frame_id'])

    def publish_scour(self, stamp_ns, sc):
        depth = float(sc['max_depth'])
        self._publish(self._pub_scour, Float64(data=depth))
        msg = PointStamped(header=self._header(stamp_ns))
        msg.point.x = float(sc['x_at_max'])
        msg.point.z = depth
        self._publish(self._pub_scour_st, msg)

    def publish_loads(self, stamp_ns, obs):
        """seawall_load (WrenchStamped: force x landward and z up [N/m], torque y = the
        moment about the landward toe, the frame's origin [N m/m]), piping_safety_factor
        (Float64) and probe_pressure_<k> (FluidPressure: gauge + probes.atmosphere [Pa])."""
        hdr = self._header(stamp_ns)
        if self._pub_load is not None and 'seawall_fx' in obs:
            self._publish(self._pub_load, ros_conv.wrench_stamped(
                hdr, obs['seawall_fx'], obs['seawall_fz'], obs['seawall_moment']))
        if 'piping_safety_factor' in obs:
            self._publish(self._pub_fs, Float64(data=float(obs['piping_safety_factor'])))
        for k, pub in enumerate(self._pub_probes):
            self._publish(pub, ros_conv.fluid_pressure(hdr, obs[f'probe_{k}'],
                                                       self._atmosphere))

    def publish_bed_profile(self, stamp_ns, profile):
        x, zb, zb0 = profile
        self._publish(self._pub_bed, ros_conv.bed_profile_cloud(self._header(stamp_ns), x,
                                                                zb, zb0))

    def publish_particles(self, stamp_ns, parts):
        self._publish(self._pub_parts, ros_conv.particles_cloud(
            self._header(stamp_ns), parts, self.settings['node.particles_decimation']))

    def _on_diagnostics(self):
        level, message, values = self.runner.report()
        arr = DiagnosticArray()
        arr.header = self._header(self.runner.stamp_ns())
        arr.status = [ros_conv.diagnostic_status(DIAG_NAME, level, message, values,
                                                 hardware_id=values['case'])]
        self._publish(self._pub_diag, arr)

    # -------------------------------------------------------------- life cycle
    def start(self):
        self._worker.start()

    def stop(self, timeout=30.0):
        """Stop the worker (it writes its last checkpoint), then close the MCAP record
        and the Rerun recording (summary section, footer; idempotent)."""
        self.runner.stop()
        if self._worker.is_alive():
            self._worker.join(timeout)
        self.closers.close()


# ------------------------------------------------------------------------------ entry points
def default_params_file():
    """config/twin_node.yaml of the checkout or the installed share folder, or None."""
    from isph_twin.params import default_config_path
    return default_config_path('twin_node')


def ros_argv(prog, ros_args, params_file=None):
    """Command line for rclpy.init: ``params_file`` (or, when ``ros_args`` names no
    --params-file, the default twin config) first, so that the user's files and -p override
    it."""
    argv = [prog]
    if params_file is None and '--params-file' not in ros_args:
        params_file = default_params_file()
    if params_file is not None:
        argv += ['--ros-args', '--params-file', params_file, '--']
    return argv + list(ros_args)


def run(argv, prog='twin_node'):
    """Start rclpy with ``argv`` (ROS arguments, program name first), run the node until
    SIGINT/SIGTERM, return an exit code (0 done, 1 failure, 2 bad configuration)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.utilities import remove_ros_args

    extra = remove_ros_args(argv)[1:]
    if extra:
        print(f'{prog}: error: unexpected arguments {extra} (ROS arguments go after '
              f'--ros-args)', file=sys.stderr)
        return 2
    from rclpy.signals import SignalHandlerOptions

    from isph_twin.io.shutdown import GracefulExit
    # SIGINT/SIGTERM: GracefulExit (main thread) ends the spin loop; then the worker stops,
    # writes its checkpoint, and the MCAP and Rerun outputs are closed (node.stop)
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        with GracefulExit() as stop:
            node = TwinNode()
            stop.add(node.stop)
            node.start()
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            while not stop.requested and rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
            if stop.requested:
                node.get_logger().info(f'{signal_name(stop.signum)}: stopping (closing the '
                                       f'outputs)')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as e:
        print(f'{prog}: error: {" ".join(str(e).split())}', file=sys.stderr)
        code = 2
    except Exception:     # noqa: B902 (report, then exit 1)
        traceback.print_exc()
        code = 1
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def signal_name(signum):
    import signal
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f'signal {signum}'


def main(argv=None):
    """``ros2 run isph_twin twin_node [--ros-args ...]``."""
    argv = list(sys.argv if argv is None else argv)
    prog = os.path.basename(argv[0]) if argv else 'twin_node'
    return run(ros_argv(argv[0] if argv else prog, argv[1:]), prog=prog)


if __name__ == '__main__':
    sys.exit(main())
