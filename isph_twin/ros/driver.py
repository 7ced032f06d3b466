"""The twin node's driver, free of rclpy: what the node hands its messages to.

- :class:`InputGate` checks an input sample (stamp, frame, finite values), the Twin's
  ``check_input`` its range, and a :class:`isph_twin.twin.forcing.ForcingSeries` keeps the
  accepted samples of the driving input (value at a time, pruning);
- :class:`Runner` is the worker: it paces the model against the input clock
  (``node.pacing``), steps the twin (through its supervisor), applies resets and pauses between
  steps, and hands outputs to a sink at their rates; :class:`Throttle` limits repeated warnings;
- :class:`NodeRecording` records inputs and outputs as a rosbag2 MCAP bag; ``make_checkpointer``
  and ``resume_path`` build the checkpoints of a node (its supervisor comes from
  :func:`isph_twin.twin.supervisor.from_config`, as the offline runner's does);
  ``check_cloud_rate`` refuses a particles cloud beyond ``node.max_cloud_rate``.

The ROS side (:mod:`isph_twin.ros.node`) declares the parameters, subscribes and publishes,
and calls into these; they are tested without a ROS graph (test_node_logic.py).
"""

import collections
import math
import os
import threading
import time
import traceback

from isph_twin.core.loads import LOAD_KEYS
from isph_twin.io.ros_conv import NS_PER_S
from isph_twin.io.ros_conv import seconds_to_ns
from isph_twin.twin.forcing import ForcingSeries
from isph_twin.twin.forcing import InputRejected

# node.* parameters that cannot change while the node runs (QoS and buffer sizes)
READ_ONLY_NODE = frozenset({'node.input_queue', 'node.forcing_backlog'})
INPUT_KINDS = ('inflow', 'water_level')
DIAG_NAME = 'isph_twin: twin'
# while nothing flows, a paced model waits until the input clock is this far ahead, then jumps
# to it (an idle jump cut to the clock): at most 20 idle passes per wall-clock second, and a lag
# under this while idle
IDLE_PACE_S = 0.05


def is_live(name):
    """True for the parameters the node applies while it runs (node.*, except queue sizes)."""
    return name.startswith('node.') and name not in READ_ONLY_NODE


def node_settings(cfg):
    """The node.* part of a flat config."""
    return {k: v for k, v in cfg.items() if k.startswith('node.')}


def check_frame_id(frame_id):
    """Raise ValueError unless ``frame_id`` is a usable tf2 frame name."""
    if not frame_id:
        raise ValueError('node.frame_id: must not be empty')
    if frame_id.startswith('/'):
        raise ValueError(f'node.frame_id: {frame_id!r} must not start with "/" (tf2 names)')
    if any(c.isspace() for c in frame_id):
        raise ValueError(f'node.frame_id: {frame_id!r} must not contain white space')


# ------------------------------------------------------------------- pure parts (no rclpy)
class InputGate:
    """Cheap checks of one input sample, done on the executor thread: finite values, the
    expected frame (or empty), a set stamp, not too far ahead of the clock, and stamps that do
    not go backwards (per input; an equal stamp replaces the previous sample)."""

    def __init__(self):
        self.newest = {}

    def check(self, kind, stamp_ns, frame_id, values, expected_frame, now_ns=0,
              max_future_ns=0):
        for v in values:
            if not math.isfinite(v):
                raise InputRejected('nonfinite', f'{kind}: non-finite value {v!r}')
        if frame_id and frame_id != expected_frame:
            raise InputRejected('frame', f'{kind}: frame_id {frame_id!r} is not the model '
                                f'frame {expected_frame!r}')
        if stamp_ns <= 0:
            raise InputRejected('stamp', f'{kind}: header.stamp is unset ({stamp_ns} ns)')
        if max_future_ns > 0 and now_ns > 0 and stamp_ns > now_ns + max_future_ns:
            raise InputRejected('stamp', f'{kind}: stamp is {(stamp_ns - now_ns) / NS_PER_S:.3f}'
                                f' s ahead of the node clock')
        prev = self.newest.get(kind)
        if prev is not None and stamp_ns < prev:
            raise InputRejected('stamp', f'{kind}: stamp goes backwards by '
                                f'{(prev - stamp_ns) / NS_PER_S:.6f} s')
        self.newest[kind] = stamp_ns


def input_clock_ns(newest_ns, recv_ns, now_ns):
    """Current time on the input axis: the newest stamp plus the node-clock time since it
    arrived (never less than the stamp, e.g. when /clock jumps back)."""
    return newest_ns + max(0, now_ns - recv_ns)


def pacing_target_ns(pacing, newest_ns, recv_ns, now_ns):
    """Input time the model may advance to; None means unbounded (free pacing)."""
    if pacing == 'free':
        return None
    if pacing == 'input':
        return newest_ns
    if pacing == 'realtime':
        return input_clock_ns(newest_ns, recv_ns, now_ns)
    raise ValueError(f'unknown pacing {pacing!r}')


class Throttle:
    """At most one message per ``period`` seconds per key; counts what it held back."""

    def __init__(self, clock=time.monotonic):
        self._clock = clock
        self._last = {}
        self._held = collections.Counter()
        self._lock = threading.Lock()

    def __call__(self, key, period):
        """Return None to stay quiet, else the number of messages held back since the last."""
        now = self._clock()
        with self._lock:
            last = self._last.get(key)
            if last is not None and now - last < period:
                self._held[key] += 1
                return None
            self._last[key] = now
            return self._held.pop(key, 0)


def _values_text(values):
    return '' if values is None else ' '.join(f'{v:.6g}' for v in values)


def _suffix(held):
    return f' ({held} more since the last report)' if held else ''


class Runner:
    """Drives a Twin from input samples on a worker thread. No rclpy: the clock is a callable
    returning node-clock nanoseconds, ``sink`` gets the outputs (publish_scour,
    publish_bed_profile, publish_particles: stamp in ns and the Twin's data; publish_loads,
    where the sink has it: stamp and :meth:`isph_twin.twin.twin.Twin.observe`'s dict), ``log`` is a
    logger with info/warning/error. Thread use: :meth:`offer`, :meth:`reject`, :meth:`request`
    and :meth:`report` from the executor; :meth:`run` on the worker."""

    def __init__(self, twin, settings, clock_ns, sink, log, monotonic=time.monotonic,
                 supervisor=None, checkpointer=None, outputs=None, checkpoint_on_exit=True):
        from isph_twin.core.solver import SimulationDiverged
        self._diverged_exc = SimulationDiverged
        self.tw = twin
        self.sup = supervisor
        self.ck = checkpointer
        self.ck_on_exit = bool(checkpoint_on_exit)
        self.outputs = outputs
        self.kind = twin.forcing_kind
        if self.kind not in INPUT_KINDS:
            raise ValueError(f'Twin.forcing_kind must be one of {INPUT_KINDS}, got '
                             f'{self.kind!r}')
        self.settings = dict(settings)
        self._clock_ns = clock_ns
        self._sink = sink
        self._log = log
        self._mono = monotonic
        self._throttle = Throttle(monotonic)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        backlog = int(settings['node.forcing_backlog'])
        self._inbox = collections.deque(maxlen=backlog)
        self._commands = collections.deque()
        # forcing.factor scales the streamed input as it scales a bag's in isph-twin run
        self.series = ForcingSeries(self.kind, maxlen=backlog,
                                    factor=twin.cfg['forcing.factor'])
        # state: written by the worker (rejections also by the executor), read by report()
        self.state = 'waiting'
        self.error = ''
        self.t0_ns = int(clock_ns())    # provisional until the first driving sample
        self.anchored = False
        self.newest_ns = None
        self.newest_recv_ns = None
        self.sim_t = float(twin.t)
        self.forcing = None
        self.recorded = {}
        self.steps = 0
        self.idle_steps = 0
        self.busy_s = 0.0
        self.last_dt = float('nan')
        self._flow_dt = float('nan')     # the last step's dt that was not an idle jump
        self._idle_last = False          # the last step was an idle jump
        self.ppe_iterations = 0
        self.ppe_residual = float('nan')
        self.n_particles = len(twin.particles()['kind'])
        self.max_depth = float('nan')
        self.bottom_reached = False
        self.depth_error = None
        self.checks = self._new_checks()
        # the newest observed scalars and the extremes of the load outputs since the start
        self.obs = {}
        self.accepted = 0
        self.rejected = 0
        self.rejected_by = collections.Counter()
        self.last_rejection = ''
        self.dropped = 0
        self.model_warnings = 0
        self.last_model_warning = ''
        self.published = collections.Counter()
        self._last_pub = {}
        self._paused_at = None
        self._paused_from = 'running'
        self._warned_unused = False
        self._prev_report = None
        self._rejected_at_report = 0
        self._t_run = monotonic()

    # ------------------------------------------------------------------ executor side
    def offer(self, kind, stamp_ns, values, recv_ns):
        """Queue a sample that passed the gate (never blocks; the oldest drops when full)."""
        with self._lock:
            self.accepted += 1
            if len(self._inbox) == self._inbox.maxlen:
                self.dropped += 1
            self._inbox.append((kind, int(stamp_ns), tuple(values), int(recv_ns)))
        self._wake.set()

    def reject(self, kind, exc):
        """Count a refused sample and warn (throttled per input and check)."""
        what = getattr(exc, 'what', 'range')
        with self._lock:
            self.rejected += 1
            self.rejected_by[f'{kind}.{what}'] += 1
            self.last_rejection = str(exc)
            total = self.rejected
        held = self._throttle(('reject', kind, what), self.settings['node.warn_throttle'])
        if held is not None:
            self._log.warning(f'rejected input: {exc} ({total} rejected in all)'
                              + _suffix(held))

    def request(self, command):
        """Queue 'reset', 'pause' or 'resume' for the worker."""
        if command not in ('reset', 'pause', 'resume'):
            raise ValueError(f'unknown command {command!r}')
        with self._lock:
            self._commands.append(command)
        self._wake.set()

    def stop(self):
        self._stop.set()
        self._wake.set()

    def stamp_ns(self):
        """Input-axis stamp of the current model time."""
        return self.t0_ns + seconds_to_ns(self.sim_t)

    def report(self):
        """(level, message, values) for diagnostics; the real-time factor and solver speed are
        taken over the time since the previous call."""
        s = self.settings
        now_ns = self._clock_ns()
        mono = self._mono()
        with self._lock:
            state, error, sim_t = self.state, self.error, self.sim_t
            busy, rejected, last_rej = self.busy_s, self.rejected, self.last_rejection
            newest, recv, t0 = self.newest_ns, self.newest_recv_ns, self.t0_ns
            by = dict(self.rejected_by)
            recorded = dict(self.recorded)
        prev = self._prev_report
        self._prev_report = (mono, sim_t, busy)
        rtf = speed = float('nan')
        if prev is not None and mono > prev[0]:
            rtf = (sim_t - prev[1]) / (mono - prev[0])
            if busy > prev[2]:
                speed = (sim_t - prev[1]) / (busy - prev[2])
        new_rejections = rejected - self._rejected_at_report
        self._rejected_at_report = rejected
        lag = lag_clock = age = float('nan')
        if newest is not None:
            lag = (newest - t0) / NS_PER_S - sim_t
            lag_clock = (input_clock_ns(newest, recv, now_ns) - t0) / NS_PER_S - sim_t
            age = max(0, now_ns - recv) / NS_PER_S
        sup = self.sup.diagnostics() if self.sup is not None else None
        level, notes = 'OK', []
        if state in ('diverged', 'failed', 'error'):
            level = 'ERROR'
            notes.append(error)
        elif state == 'running':
            if sup is not None and sup['state'] == 'RECOVERING':
                level = 'WARN'
                notes.append(f'recovering (time step x {sup["dt_scale"]:.3g} after '
                             f'{sup["faults"]} fault(s), last: {sup["last_fault"]})')
            behind = lag_clock if s['node.pacing'] == 'realtime' else lag
            if behind > s['node.lag_warn']:
                level = 'WARN'
                notes.append(f'lagging {behind:.2f} s behind the input'
                             + ('' if math.isnan(rtf) else f', real-time factor {rtf:.2f}'))
                held = self._throttle(('lag',), s['node.warn_throttle'])
                if held is not None:
                    self._log.warning(f'solver {notes[-1]} (sim time {sim_t:.3f} s)')
            if s['node.input_timeout'] > 0 and age > s['node.input_timeout']:
                level = 'WARN'
                notes.append(f'no {self.kind} for {age:.1f} s (holding the last value)')
        checks = self.checks
        if checks.state != 'ok':
            if level == 'OK':
                level = 'WARN'
            notes.append('degraded: ' + '; '.join(checks.reasons))
        if new_rejections:
            if level == 'OK':
                level = 'WARN'
            notes.append(f'{new_rejections} input(s) rejected, last: {last_rej}')
        message = state + (': ' + '; '.join(notes) if notes else '')
        values = collections.OrderedDict([
            ('state', state),
            ('case', self.tw_case()),
            ('forcing_kind', self.kind),
            ('pacing', s['node.pacing']),
            ('sim_time', sim_t),
            ('stamp', self.t0_ns + seconds_to_ns(sim_t)),
            ('real_time_factor', rtf),
            ('solver_speed', speed),
            ('lag', lag),
            ('lag_clock', lag_clock),
            ('input_age', age),
            ('particles', self.n_particles),
            ('steps', self.steps),
            ('idle_steps', self.idle_steps),
            ('dt', self.last_dt),
            ('ppe_iterations', self.ppe_iterations),
            ('ppe_residual', self.ppe_residual),
            ('max_scour_depth', self.max_depth),
            ('max_scour_depth_is_lower_bound', self.bottom_reached),
            ('max_scour_depth_resolution_error',
             'not estimated' if self.depth_error is None else self.depth_error),
            ('forcing', _values_text(self.forcing)),
            ('rejected_inputs', rejected),
            ('rejected_by', ' '.join(f'{k}={v}' for k, v in sorted(by.items()))),
            ('last_rejection', last_rej),
            ('accepted_inputs', self.accepted),
            ('dropped_inputs', self.dropped),
            ('outputs_published', ' '.join(f'{k}={v}' for k, v in
                                           sorted(self.published.items()))),
            ('model_warnings', self.model_warnings),
            ('last_model_warning', self.last_model_warning),
            ('error', error),
            ('water_checks', checks.state),
            ('water_checks_reasons', '; '.join(checks.reasons)),
            ('wall_crossings', checks.wall_crossings),
            ('wall_guard_corrections', checks.guard_corrections),
            ('particles_left', checks.particles_left),
        ])
        values.update(self._load_values())
        for kind, (stamp, vals) in sorted(recorded.items()):
            values[f'recorded_{kind}'] = _values_text(vals)
        if sup is not None:
            values['supervisor'] = sup['state']
            for k, v in sup.items():
                values[f'supervisor.{k}'] = '' if v is None else v
        if self.ck is not None:
            values['checkpoint.dir'] = self.ck.dir
            values['checkpoint.saved'] = self.ck.saved
            values['checkpoint.last_path'] = self.ck.last_path or ''
            values['checkpoint.errors'] = self.ck.errors
            values['checkpoint.last_error'] = self.ck.last_error or ''
        if self.outputs is not None:
            for name, rep in self.outputs.report().items():
                for k in ('messages', 'logged', 'dropped', 'errors', 'last_error'):
                    if k in rep:
                        values[f'{name}.{k}'] = '' if rep[k] is None else rep[k]
        return level, message, values

    def tw_case(self):
        cfg = getattr(self.tw, 'cfg', None)
        return str(cfg.get('case', '')) if isinstance(cfg, dict) else ''

    # ------------------------------------------------------------------ worker side
    def run(self):
        """Worker loop until :meth:`stop`; never raises. Last, a checkpoint (when configured
        and the state is good)."""
        self._t_run = self._mono()
        try:
            if self.outputs is not None:
                self.outputs.call('begin', self.tw.case)
            self.start_outputs()
        except Exception as e:     # noqa: B902 (the worker must not die)
            self._fail(e)
        while not self._stop.is_set():
            try:
                self.iterate()
            except Exception as e:     # noqa: B902
                self._fail(e)
        self.final_checkpoint()

    def final_checkpoint(self):
        """Save a checkpoint at shutdown (checkpoint.on_exit); the path or None."""
        if self.ck is None or not self.ck_on_exit or self.state in ('failed', 'diverged'):
            return None
        from isph_twin.twin.checkpoint import CheckpointError
        try:
            path = self.ck.save()
        except CheckpointError as e:
            self._log.error(f'final checkpoint not written: {e}')
            return None
        self._log.info(f'checkpoint at t = {self.sim_t:.4f} s: {path}')
        return path

    def start_outputs(self):
        """Publish every output once (the initial state, or the state after a reset)."""
        self._publish(force=True)

    def _fail(self, exc):
        with self._lock:
            self.state = 'failed'
            self.error = f'{type(exc).__name__}: {exc}'
        self._log.error(f'twin worker failed: {self.error}\n{traceback.format_exc()}')

    def _wait(self, seconds):
        self._wake.wait(seconds)

    def iterate(self):
        """One pass: commands, inbox, then one step or a wait."""
        self._wake.clear()
        self._commands_pass()
        self._ingest()
        if self.state in ('diverged', 'failed', 'error', 'paused') or not self.anchored:
            self._wait(0.1)
            return
        s = self.settings
        t_in = self.stamp_ns()
        target = pacing_target_ns(s['node.pacing'], self.newest_ns, self.newest_recv_ns,
                                  self._clock_ns())
        # a step may start only when it ends by the target (estimated by the previous dt of a
        # flowing step; an idle jump is cut to end there): the model never runs ahead of the
        # input time, it trails it by less than one step
        if self._idle_last:
            est = seconds_to_ns(IDLE_PACE_S)
        else:
            est = seconds_to_ns(self._flow_dt) if math.isfinite(self._flow_dt) else 0
        if target is not None and (t_in >= target or t_in + est > target):
            if s['node.pacing'] == 'realtime':
                self._wait(min(0.05, max(0.001, (t_in + est - target) / NS_PER_S)))
            else:
                self._wait(0.1)
            return
        forcing = self.series.at(t_in)
        self._apply(forcing)
        self.forcing = forcing
        t_start = self._mono()
        # an idle jump (nothing flows) ends at the target at the latest: a whole idle interval
        # would put the model ahead of the input clock and, waiting for the next one to fit,
        # up to an interval behind it (1 s in the seawall twin) when the flow starts
        until = None if target is None else (target - self.t0_ns) / NS_PER_S
        if self.sup is not None:
            res = self.sup.step(idle_until=until)
            if not res.ok:
                self._on_fault(res, self._mono() - t_start)
                return
            rep = res.step
        else:
            try:
                rep = self.tw.step(idle_until=until)
            except self._diverged_exc as e:
                with self._lock:
                    self.state = 'diverged'
                    self.error = f'model diverged at t = {self.sim_t:.4f} s: {e}'
                self._log.error(self.error + '; keeping the last good outputs, call ~/reset')
                return
        busy = self._mono() - t_start
        with self._lock:
            self.sim_t = float(self.tw.t)
            self.busy_s += busy
            self.steps += 1
            self.last_dt = float(rep.dt)
            self._idle_last = bool(rep.idle)
            if rep.idle:
                self.idle_steps += 1
            else:
                self._flow_dt = float(rep.dt)
                self.ppe_iterations = int(rep.ppe_iterations)
                self.ppe_residual = float(rep.ppe_residual)
            self.n_particles = int(rep.n_particles)
        self.series.prune(self.stamp_ns())
        if not rep.idle:
            self._warn_checks(self.checks.check_step(rep, self.sim_t))
        if rep.warnings:
            self.model_warnings += len(rep.warnings)
            self.last_model_warning = str(rep.warnings[-1])
            held = self._throttle(('model',), s['node.warn_throttle'])
            if held is not None:
                self._log.warning(f'model at t = {self.sim_t:.4f} s: {rep.warnings[-1]}'
                                  + _suffix(held))
        if self.outputs is not None:
            self.outputs.call('step', self.tw.case, rep, self._mono() - self._t_run)
        if self.ck is not None:
            path = self.ck.maybe_save()
            if path is not None:
                self._log.info(f'checkpoint at t = {self.sim_t:.4f} s: {path}')
        self._publish()

    def _on_fault(self, res, busy):
        """A supervised step failed: the twin is back at the last good snapshot (RECOVERING,
        retried by the next pass with a reduced step) or stepping stopped (ERROR)."""
        from isph_twin.twin.supervisor import ERROR
        f = res.fault
        with self._lock:
            self.busy_s += busy
            self.sim_t = float(self.tw.t)
            if res.state == ERROR:
                self.state = 'error'
                what = 'no fault' if f is None else f'{f.kind} at t = {f.t:.4f} s: {f.message}'
                self.error = (f'stopped after {self.sup.consecutive} failed attempts in a row '
                              f'(supervisor.max_retries = {self.sup.max_retries}); last fault '
                              f'{what}')
        if res.state == ERROR:
            self._log.error(f'{self.error}; holding the last good state (t = {self.sim_t:.4f} '
                            f's), call ~/reset')
            self._publish(force=True)
            return
        held = self._throttle(('fault', f.kind), self.settings['node.warn_throttle'])
        if held is not None:
            self._log.warning(f'fault {f.kind} at t = {f.t:.4f} s: {f.message}; rolled back to '
                              f't = {res.rolled_back_to:.4f} s, time step x '
                              f'{self.sup.dt_scale:.3g}' + _suffix(held))

    def _apply(self, values):
        """Set the driving input of the Twin (a value from the forcing series)."""
        if self.kind == 'inflow':
            self.tw.set_inflow(*values)
        else:
            self.tw.set_water_level(values[0])

    def _ingest(self):
        with self._lock:
            items = list(self._inbox)
            self._inbox.clear()
        for kind, stamp, values, recv in items:
            try:
                values = self.tw.check_input(kind, values)
            except ValueError as e:
                self.reject(kind, InputRejected('range', f'{kind}: {e}'))
                continue
            if kind != self.kind:
                with self._lock:
                    self.recorded[kind] = (stamp, values)
                if not self._warned_unused:
                    self._warned_unused = True
                    self._log.warning(f'{kind} is recorded but not applied: this case is '
                                      f'driven by {self.kind}')
                continue
            try:
                self.series.add(stamp, values)
            except InputRejected as e:
                self.reject(kind, e)
                continue
            with self._lock:
                if not self.anchored:
                    # model time sim_t (0, or the time of a resumed checkpoint) is this stamp
                    self.t0_ns = stamp - seconds_to_ns(self.sim_t)
                    self.anchored = True
                    if self.state == 'waiting':
                        self.state = 'running'
                    self._log.info(f'first {kind} sample: model time 0 is stamp '
                                   f'{stamp / NS_PER_S:.9f} s')
                self.newest_ns = stamp
                self.newest_recv_ns = recv

    def _input_now(self):
        if self.newest_ns is None:
            return None
        if self.settings['node.pacing'] == 'input':
            return self.newest_ns
        return input_clock_ns(self.newest_ns, self.newest_recv_ns, self._clock_ns())

    def _commands_pass(self):
        while True:
            with self._lock:
                if not self._commands:
                    return
                cmd = self._commands.popleft()
            if cmd == 'reset':
                self._reset()
            elif cmd == 'pause':
                if self.state != 'paused':
                    self._paused_from = self.state
                    self._paused_at = self._input_now()
                    with self._lock:
                        self.state = 'paused'
                    self._log.info(f'paused at t = {self.sim_t:.4f} s')
            elif cmd == 'resume' and self.state == 'paused':
                now = self._input_now()
                if (self.settings['node.pacing'] != 'free' and self._paused_at is not None
                        and now is not None):
                    self.t0_ns += max(0, now - self._paused_at)   # no catch-up burst
                with self._lock:
                    state = self._paused_from
                    if state in ('waiting', 'paused'):
                        state = 'running' if self.anchored else 'waiting'
                    self.state = state
                self._log.info(f'resumed at t = {self.sim_t:.4f} s')

    def _reset(self):
        if self.sup is not None:
            self.sup.reset()
        else:
            self.tw.reset()
        now = self._input_now()
        with self._lock:
            self.sim_t = float(self.tw.t)
            if now is not None:
                self.t0_ns = now
                self.series.restart()
            else:
                self.t0_ns = int(self._clock_ns())
            if self.state == 'paused':      # a reset keeps a pause; resume continues
                self._paused_from = 'running' if self.anchored else 'waiting'
                self._paused_at = now
            else:
                self.state = 'running' if self.anchored else 'waiting'
            self.error = ''
            self.steps = self.idle_steps = 0
            self.busy_s = 0.0
            self._prev_report = None
            self.checks = self._new_checks()
            self.obs = {}
        self._log.info(f'reset: model time 0 is stamp {self.t0_ns / NS_PER_S:.9f} s')
        self.start_outputs()

    def _new_checks(self):
        from isph_twin.core.health import WaterChecks
        return WaterChecks(getattr(getattr(self.tw, 'case', None), 'limits', ()))

    def _warn_checks(self, found):
        for msg in found:
            self._log.warning(f'state check failed: {msg}; the twin is degraded until ~/reset')

    def _due(self, topic, rate, now, force):
        if rate <= 0.0:
            return False
        last = self._last_pub.get(topic)
        if force or last is None or now - last >= 1.0 / rate:
            self._last_pub[topic] = now
            return True
        return False

    def _publish(self, force=False):
        s = self.settings
        now = self._mono()
        stamp = self.stamp_ns()
        scour_due = self._due('scour', s['node.scour_rate'], now, force)
        load_due = self._due('loads', s['node.load_rate'], now, force)
        obs = None
        if scour_due or load_due:
            obs = self._observe()
        if scour_due:
            sc = self.tw.scour()
            self.max_depth = float(sc['max_depth'])
            self.bottom_reached = bool(sc.get('bottom_reached', False))
            self.depth_error = sc.get('resolution_error')
            if self.steps and obs:
                self._warn_checks(self.checks.check_row(obs, self.sim_t))
            self._sink.publish_scour(stamp, sc)
            self.published['scour'] += 1
        if load_due and obs:
            fn = getattr(self._sink, 'publish_loads', None)
            if fn is not None:
                fn(stamp, obs)
                self.published['loads'] += 1
            if self.outputs is not None:
                # the same row the offline runner hands its sinks (Rerun logs its scalars)
                row = {'t': self.sim_t, 'step': self.steps, 'wall_s': now - self._t_run, **obs}
                self.outputs.call('output', self.tw.case, row)
        if self._due('bed_profile', s['node.bed_profile_rate'], now, force):
            self._sink.publish_bed_profile(stamp, self.tw.bed_profile())
            self.published['bed_profile'] += 1
        if self._due('particles', s['node.particles_rate'], now, force):
            parts = self.tw.particles()
            self.n_particles = len(parts['kind'])
            self._sink.publish_particles(stamp, parts)
            self.published['particles'] += 1

    def _observe(self):
        """The twin's observed scalars (:meth:`isph_twin.twin.twin.Twin.observe`: scour,
        seepage, wall load, probes), kept for the diagnostics (the extremes are the twin's
        :attr:`~isph_twin.twin.twin.Twin.load_peaks`, sampled after every step)."""
        fn = getattr(self.tw, 'observe', None)
        if fn is None:
            case = getattr(self.tw, 'case', None)
            fn = getattr(case, 'observe', None)
        if fn is None:
            return {}
        obs = {k: float(v) for k, v in fn().items()}
        self.obs = obs
        return obs

    def _load_values(self):
        """Diagnostics of the load and seepage outputs: the newest value, the largest (the
        smallest safety factor) and its simulated time."""
        out = collections.OrderedDict()
        obs = self.obs
        peaks = getattr(self.tw, 'load_peaks', None)
        rep = peaks.report() if peaks is not None else {}
        for k in LOAD_KEYS:
            if k not in obs:
                continue
            out[k] = obs[k]
            which = 'min' if k == 'piping_safety_factor' else 'max'
            r = rep.get(k, {})
            v, t = r.get(which), r.get(f't_at_{which}')
            out[f'{k}_{which}'] = float('nan') if v is None else v
            out[f'{k}_{which}_t'] = float('nan') if t is None else t
        for k in sorted(obs):
            if k.startswith('probe_'):
                out[k] = obs[k]
        return out


# ------------------------------------------------------------------------------ outputs
class NodeRecording:
    """The node's MCAP record (rosbag2 Jazzy bag folder ``out_dir``, made with
    :func:`isph_twin.io.record.from_params`; a bag already there is an error): every input message
    as received, logged at its receive time on the node clock, and every output message as
    published (diagnostics included), logged at its publish time; the header stamps keep what
    the messages carry (outputs: the simulated time on the input axis). Plus ``/geometry``
    (visualization_msgs/MarkerArray of the outlines) once at the start. A sink of
    :class:`isph_twin.io.sinks.GuardedSinks`: ``message`` from any thread (the
    recorder locks)."""

    name = 'mcap'

    def __init__(self, cfg, out_dir, clock_ns, run_info=None):
        from isph_twin.io import record
        from isph_twin.io.sinks import RUN_RECORD
        meta = {RUN_RECORD: {str(k): str(v) for k, v in (run_info or {}).items()}}
        self.rec = record.from_params(cfg, out_dir=out_dir, metadata=meta)
        self.frame_id = cfg['node.frame_id']
        self._clock_ns = clock_ns
        self._closed = False

    def add_topic(self, name, msg_type, qos):
        self.rec.add_topic(name, msg_type, qos)

    def begin(self, case):
        from visualization_msgs.msg import MarkerArray

        from isph_twin.io.sinks import case_geometry
        from isph_twin.io.sinks import geometry_markers
        from isph_twin.io.sinks import latched_qos
        geo = case_geometry(case)
        if geo:
            now = max(0, int(self._clock_ns()))
            self.rec.add_topic('/geometry', MarkerArray, latched_qos())
            self.rec.write('/geometry', geometry_markers(geo, now, self.frame_id), now)

    def message(self, topic, msg, t_ns):
        self.rec.write(topic, msg, max(0, int(t_ns)))

    def stats(self):
        files = [f.path for f in self.rec.files]
        return {'dir': self.rec.bag_dir, 'files': files,
                'bytes': sum(os.path.getsize(p) for p in files if os.path.isfile(p)),
                'messages': sum(t.count for t in self.rec.topics.values()),
                'topics': {t.name: t.count for t in self.rec.topics.values()}}

    def close(self):
        if not self._closed:
            self._closed = True
            self.rec.close()


def resume_path(spec):
    """The checkpoint file named by ``checkpoint.resume`` / ``--resume``: the file itself, or
    the newest checkpoint in a folder; CheckpointError when there is none."""
    from isph_twin.twin import checkpoint
    if os.path.isdir(spec):
        path = checkpoint.latest(spec)
        if path is None:
            raise checkpoint.CheckpointError(f'{spec}: no checkpoint_NNNNNN.npz in this folder')
        return path
    return spec


def make_checkpointer(twin, cfg, supervisor=None):
    """A :class:`isph_twin.twin.checkpoint.Checkpointer` into ``checkpoint.dir`` (None
    when empty)."""
    if not cfg.get('checkpoint.dir'):
        return None
    from isph_twin.twin.checkpoint import Checkpointer
    return Checkpointer(twin, cfg['checkpoint.dir'], every_s=cfg['checkpoint.every'],
                        keep=cfg['checkpoint.keep'], supervisor=supervisor)


def cloud_rate_mb(n_particles, rate, decimation):
    """Bandwidth of the particles cloud [MB/s]."""
    from isph_twin.io.ros_conv import cloud_bytes
    return rate * cloud_bytes(-(-int(n_particles) // int(decimation))) / 1.0e6


def check_cloud_rate(n_particles, settings):
    """Raise ValueError when the particles cloud would exceed node.max_cloud_rate."""
    rate, dec = settings['node.particles_rate'], settings['node.particles_decimation']
    mb = cloud_rate_mb(n_particles, rate, dec)
    if mb > settings['node.max_cloud_rate']:
        raise ValueError(f'unsafe: the particles cloud would need {mb:.1f} MB/s '
                         f'({n_particles} particles / {dec} at {rate} Hz), above '
                         f'node.max_cloud_rate = {settings["node.max_cloud_rate"]} MB/s; '
                         f'raise node.particles_decimation or lower node.particles_rate')
