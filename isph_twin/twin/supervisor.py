"""Fault supervision of a :class:`isph_twin.twin.twin.Twin`: detect a bad step, roll back to the
last good in-memory state, retry with a smaller time step, and after repeated failures stop
stepping (state ERROR) while the last good outputs stay available. Plain Python; no ROS here.

    sup = Supervisor(tw, max_retries=3, dt_factor=0.5, keep_every=1)
    r = sup.step()          # one attempt: r.ok, r.step (TwinStep), r.fault (Fault or None)
    sup.state               # 'OK', 'RECOVERING' (after a fault, step reduced) or 'ERROR'
    sup.last_good_outputs() # scour, bed profile, particles of the last good state
    sup.diagnostics()       # state, counters, last fault, dt scale: for the diagnostics topic
    sup.reset()             # back to the initial state, state OK

Faults (``Fault.kind``), checked after every step that moved the model:

- ``nonfinite``: NaN or Inf in positions, velocities or pressures (or the model raised
  SimulationDiverged of kind 'nonfinite');
- ``out_of_bounds``: a moving particle outside the model's bounds (or SimulationDiverged of
  kind 'out_of_bounds');
- ``diverged``: another SimulationDiverged, or a moving particle faster than ``speed_factor``
  times the free-fall speed over the height of the model's domain, sqrt(2 g (z1 - z0)) (no
  water in that box moves so fast; the adaptive step shrinks with the speed, so the Courant test
  never sees such a flow: a pipeline run at D/dx = 20 whose speeds grew to 1e28 m/s stepped on
  with ever smaller steps for 25 minutes, 2026-12-25; no bound without bounds or gravity);
- ``ppe``: the pressure solve did not converge (residual above ``ppe_factor`` x solver.ppe_tol,
  not finite, or the step's code ``ppe_not_converged``);
- ``cfl``: the step moved a particle too far, max|v| dt > ``cfl_limit`` h after the step, or a
  fixed time step exceeded the CFL limit (the step's code ``dt_over_cfl``);
Faults are recognised by exception type, ``SimulationDiverged.kind`` and the step's codes
(``isph_twin.core.solver.STEP_CODES``), never by message text.
- ``exception``: any other exception from the step (its type and text are kept).

On a fault the twin is put back to the last good snapshot (taken every ``keep_every`` good
steps; :meth:`Twin.snapshot` is a deep copy of the state: about 0.1 ms for 2,400 particles and
measured per run in ``snapshot_ms``), the driving input the caller set last is applied again
(a rollback must not bring back an old input), and the step is reduced: the adaptive step's cap
(``solver.dt_max``, taken at most as the last good dt) and Courant number (``solver.cfl``), or
a fixed ``solver.dt``, are multiplied by ``dt_factor`` (through the solver's
``set_step_scale``; the supervisor writes no solver field). Every ``restore_after`` good steps the
reduction is undone by one level; at level 0 the configured values are back exactly and the
state returns to OK. A fault soon after the step was restored doubles the good steps needed
before the next restore (so a configuration that always fails at its own dt costs a fault every
restore_after, 2 restore_after, 4 restore_after ... steps, not every few steps).

One call of :meth:`step` is one attempt: a fault returns at once (the retry is the next call),
so a call never takes much longer than a step. The failures count as consecutive until the run
gets past the time where the first of them happened; when ``max_retries`` retries in a row
have failed too, the state is ERROR: :meth:`step` returns without stepping, the twin holds the
last good state (so :meth:`last_good_outputs` and the twin's own outputs keep serving it) until
:meth:`reset` (or :meth:`resume`, which tries again from there with the step at its smallest).

After every :meth:`step` the twin holds a good state: the one the step produced, or the
snapshot it was rolled back to.
"""

from dataclasses import dataclass
import math
import time
import traceback

import numpy as np

from isph_twin.core import sph
from isph_twin.core.solver import SimulationDiverged

OK = 'OK'
RECOVERING = 'RECOVERING'
ERROR = 'ERROR'
FAULT_KINDS = ('nonfinite', 'out_of_bounds', 'diverged', 'ppe', 'cfl', 'exception')
# case attributes that hold the external input (set by Twin.set_inflow / set_water_level);
# a rollback keeps their current values instead of the snapshot's
INPUT_ATTRS = ('speed', 'level', 'inflow_u')


@dataclass
class Fault:
    """One detected fault: kind (one of FAULT_KINDS), message, model time and twin step count
    where the failed step started, wall-clock time (time.time())."""

    kind: str
    message: str
    t: float
    step: int
    wall: float


@dataclass
class SupervisedStep:
    """What one :meth:`Supervisor.step` call did: ``ok`` (a good step was taken), ``step`` (the
    TwinStep, None when no good step), ``fault`` (the fault found, or None), ``state`` after
    the call, and ``rolled_back_to`` (model time of the snapshot restored, or None)."""

    ok: bool
    step: object
    fault: Fault
    state: str
    rolled_back_to: float = None


class Supervisor:
    """Wrap ``twin`` with fault detection, rollback, step reduction and an ERROR state (see the
    module docstring). ``max_retries``: retries in a row before ERROR; ``dt_factor`` (0 < f < 1):
    step reduction per fault; ``keep_every``: good steps between snapshots; ``restore_after``:
    good steps per level of step restoration; ``cfl_limit``: post-step Courant number max|v|
    dt / h that counts as a fault; ``ppe_factor``: PPE residual over solver.ppe_tol that counts
    as non-convergence; ``speed_factor``: a speed above this times the free-fall speed over the
    domain's height counts as diverged; ``clock``: wall-clock source for the fault records."""

    def __init__(self, twin, max_retries=3, dt_factor=0.5, keep_every=1, restore_after=20,
                 cfl_limit=1.0, ppe_factor=10.0, speed_factor=4.0, clock=time.time):
        if int(max_retries) < 0:
            raise ValueError(f'max_retries must be >= 0, got {max_retries!r}')
        if not 0.0 < float(dt_factor) < 1.0:
            raise ValueError(f'dt_factor must lie in (0, 1), got {dt_factor!r}')
        if int(keep_every) < 1 or int(restore_after) < 1:
            raise ValueError('keep_every and restore_after must be >= 1')
        if not (float(cfl_limit) > 0.0 and float(ppe_factor) >= 1.0):
            raise ValueError('cfl_limit must be > 0 and ppe_factor >= 1')
        if not float(speed_factor) >= 1.0:
            raise ValueError(f'speed_factor must be >= 1, got {speed_factor!r}')
        self.twin = twin
        self.max_retries = int(max_retries)
        self.dt_factor = float(dt_factor)
        self.keep_every = int(keep_every)
        self.restore_after = int(restore_after)
        self.cfl_limit = float(cfl_limit)
        self.ppe_factor = float(ppe_factor)
        self.speed_factor = float(speed_factor)
        self.clock = clock
        self.counters = {k: 0 for k in FAULT_KINDS}
        self.totals = dict(good_steps=0, faults=0, rollbacks=0, retries=0, steps_lost=0,
                           dt_reductions=0, dt_restores=0, snapshots=0, errors=0, resets=0)
        self.snapshot_ms = None           # cost of the last snapshot [ms]
        self._snap_ms_sum = 0.0
        self.history = []                 # the last faults (Fault), at most HISTORY
        self.last_fault = None
        self._init_run()

    HISTORY = 50

    # ------------------------------------------------------------------ set-up
    def _init_run(self):
        self._orig = self.twin.case.model.step_config
        self.state = OK
        self.level = 0                    # step reductions in force
        self.consecutive = 0              # failed attempts since the run last got past a fault
        self._fail_t = None               # model time the run must pass to clear them
        self._good_since_change = 0       # good steps since the last level change
        self._hold = self.restore_after   # good steps per restoration level now
        self._since_restore = None        # good steps since the last restoration (None: none)
        self._since_snap = 0
        self._last_dt = None
        self._dt_base = None              # the adaptive cap that level 1 halves
        self._snap = None
        self._take_snapshot()

    def _take_snapshot(self):
        t0 = time.perf_counter()
        self._snap = self.twin.snapshot()
        self._snap_t = self.twin.t
        ms = (time.perf_counter() - t0) * 1e3
        self.snapshot_ms = ms
        self._snap_ms_sum += ms
        self._since_snap = 0
        self.totals['snapshots'] += 1

    # ------------------------------------------------------------------ inputs
    def set_inflow(self, vx, vy, vz):
        """The twin's :meth:`Twin.set_inflow` (ValueError when invalid; nothing changes)."""
        self.twin.set_inflow(vx, vy, vz)

    def set_water_level(self, z):
        """The twin's :meth:`Twin.set_water_level` (ValueError when invalid)."""
        self.twin.set_water_level(z)

    # ------------------------------------------------------------------ step control
    @property
    def model(self):
        return self.twin.case.model

    @property
    def dt_scale(self):
        return self.dt_factor ** self.level

    def _apply_level(self):
        self.model.set_step_scale(self.dt_scale, self._dt_base)

    def _reduce(self):
        if self.level == 0:
            # the cap must bite even where dt_max did not limit the step: start from the
            # last good dt when it was below the cap
            base = self._orig['dt_max']
            if self._last_dt is not None and 0.0 < self._last_dt < base:
                base = self._last_dt
            self._dt_base = base
        self.level += 1
        self.totals['dt_reductions'] += 1
        self._apply_level()
        self._good_since_change = 0

    def _maybe_restore_level(self):
        if self.level == 0 or self._good_since_change < self._hold:
            return
        self.level -= 1
        self.totals['dt_restores'] += 1
        self._apply_level()
        self._good_since_change = 0
        if self.level == 0:
            self.state = OK
            self._since_restore = 0

    # ------------------------------------------------------------------ checks
    def speed_bound(self):
        """[m/s] ``speed_factor`` sqrt(2 g (z1 - z0)) over the model's domain bounds
        (inf without bounds or gravity)."""
        m = self.model
        g = abs(float(m.gz))
        if m.bounds is None or not g > 0.0:
            return math.inf
        return self.speed_factor * math.sqrt(2.0 * g * (m.bounds[3] - m.bounds[2]))

    def _check(self, rep):
        """The fault of a completed step (kind, message), or None."""
        if rep.idle:
            return None
        m = self.model
        st = m.state
        if not (np.isfinite(st.pos).all() and np.isfinite(st.vel).all()
                and np.isfinite(st.p).all()):
            bad = int(np.count_nonzero(~(np.isfinite(st.pos).all(axis=1)
                                         & np.isfinite(st.vel).all(axis=1)
                                         & np.isfinite(st.p))))
            return 'nonfinite', f'{bad} particle(s) with a non-finite position, velocity or ' \
                                f'pressure after the step to t = {st.t:.6g} s'
        out = m.particles_outside()
        if out:
            return 'out_of_bounds', f'{out} particle(s) left the domain {m.bounds} by ' \
                                    f't = {st.t:.6g} s'
        tol = float(m.ppe.tol)
        res = float(rep.ppe_residual)
        if not math.isfinite(res) or res > self.ppe_factor * tol:
            return 'ppe', f'PPE did not converge: residual {res:.3g} (limit ' \
                          f'{self.ppe_factor * tol:.3g}) after {rep.ppe_iterations} iterations'
        if 'ppe_not_converged' in rep.codes:
            return 'ppe', f'PPE did not converge: residual {res:.3g} after ' \
                          f'{rep.ppe_iterations} iterations'
        vmax = float(sph.max_speed(st.vel, st.kind))
        bound = self.speed_bound()
        if vmax > bound:
            return 'diverged', f'max speed {vmax:.3g} m/s after the step to t = {st.t:.6g} s ' \
                               f'exceeds {self.speed_factor:g} times the free-fall speed over ' \
                               f'the height of the domain ({bound:.3g} m/s): no longer water'
        if 'dt_over_cfl' in rep.codes:
            return 'cfl', f'the step {rep.dt:.3g} s exceeds the CFL limit of the flow'
        courant = vmax * float(rep.dt) / m.h
        if not math.isfinite(courant) or courant > self.cfl_limit:
            return 'cfl', f'CFL violation: max speed {vmax:.3g} m/s x dt {rep.dt:.3g} s = ' \
                          f'{courant:.3g} h (limit {self.cfl_limit:.3g} h)'
        return None

    # ------------------------------------------------------------------ the step
    def step(self, idle_until=None):
        """One attempt at a step (see the module docstring); a :class:`SupervisedStep`.
        ``idle_until`` is passed to :meth:`Twin.step`."""
        if self.state == ERROR:
            return SupervisedStep(False, None, None, ERROR)
        tw = self.twin
        t_start, n_start = tw.t, tw.steps
        try:
            rep = tw.step(idle_until=idle_until)
        except SimulationDiverged as e:
            return self._fault(e.kind, str(e), t_start, n_start)
        except Exception as e:          # never let a numerical failure take the caller down
            where = traceback.extract_tb(e.__traceback__)[-1]
            return self._fault('exception', f'{type(e).__name__}: {e} (at {where.filename}:'
                                            f'{where.lineno})', t_start, n_start)
        bad = self._check(rep)
        if bad is not None:
            return self._fault(bad[0], bad[1], t_start, n_start)
        return self._good(rep)

    def _good(self, rep):
        self.totals['good_steps'] += 1
        if not rep.idle:
            self._last_dt = float(rep.dt)
        if self._fail_t is not None and self.twin.t > self._fail_t:
            self.consecutive = 0
            self._fail_t = None
        self._good_since_change += 1
        if self._since_restore is not None:
            self._since_restore += 1
            if self._since_restore >= 4 * self._hold:
                self._hold = self.restore_after     # a long good stretch: forget the back-off
                self._since_restore = None
        self._maybe_restore_level()
        self._since_snap += 1
        if self._since_snap >= self.keep_every:
            self._take_snapshot()
        return SupervisedStep(True, rep, None, self.state)

    def _fault(self, kind, message, t_start, n_start):
        fault = Fault(kind, message, float(t_start), int(n_start), float(self.clock()))
        self.counters[kind] += 1
        self.totals['faults'] += 1
        self.last_fault = fault
        self.history.append(fault)
        del self.history[:-self.HISTORY]
        if self._since_restore is not None and self._since_restore < self._hold:
            # failed again soon after a restoration: wait longer before the next one
            self._hold = min(2 * self._hold, self.restore_after * 1024)
        self._since_restore = None
        self.consecutive += 1
        if self._fail_t is None:
            self._fail_t = float(t_start)
        else:
            self._fail_t = max(self._fail_t, float(t_start))
        self.totals['steps_lost'] += max(0, int(n_start) - int(self._snap['steps']))
        t_back = self._rollback()
        if self.consecutive > self.max_retries:
            self.state = ERROR
            self.totals['errors'] += 1
            return SupervisedStep(False, None, fault, ERROR, t_back)
        self.totals['retries'] += 1
        self.state = RECOVERING
        self._reduce()
        return SupervisedStep(False, None, fault, RECOVERING, t_back)

    def _rollback(self):
        """Back to the last good snapshot, keeping the inputs the caller set since."""
        case = self.twin.case
        inputs = {k: getattr(case, k) for k in INPUT_ATTRS if hasattr(case, k)}
        self.twin.restore(self._snap)
        for k, v in inputs.items():
            setattr(case, k, v)
        self.totals['rollbacks'] += 1
        self._since_snap = 0
        return float(self._snap_t)

    # ------------------------------------------------------------------ control
    def advance_to(self, t_end, max_wall_s=None, max_calls=None):
        """Call :meth:`step` until t >= t_end, ERROR, the wall budget or ``max_calls``; returns
        the number of calls."""
        t0 = time.perf_counter()
        calls = 0
        while self.twin.t < t_end and self.state != ERROR:
            self.step()
            calls += 1
            if max_wall_s is not None and time.perf_counter() - t0 > max_wall_s:
                break
            if max_calls is not None and calls >= max_calls:
                break
        return calls

    def reset(self):
        """Back to the initial state with the configured step; clears ERROR (the counters and
        the fault history are kept)."""
        self.twin.reset()                  # a new model, with the configured step
        self.totals['resets'] += 1
        self._init_run()

    def resume(self):
        """Leave ERROR and try again from the last good state, at the smallest step so far."""
        if self.state != ERROR:
            return
        self.consecutive = 0
        self._fail_t = None
        self.state = RECOVERING if self.level else OK

    # ------------------------------------------------------------------ outputs
    def last_good_outputs(self):
        """Outputs of the state the twin holds (always a good one after :meth:`step`):
        ``t``, ``steps``, ``scour`` (dict), ``bed`` ((x, zb, zb0)), ``particles`` (dict of
        arrays), ``sand`` (balance)."""
        tw = self.twin
        return {'t': tw.t, 'steps': tw.steps, 'scour': tw.scour(), 'bed': tw.bed_profile(),
                'particles': tw.particles(), 'sand': tw.sand_balance()}

    def diagnostics(self):
        """A flat dict for a diagnostics message: state, level, dt scale, counters, last
        fault."""
        m = self.model
        d = {'state': self.state, 'dt_level': self.level, 'dt_scale': self.dt_scale,
             'dt_max': m.dt_max, 'cfl': m.cfl, 'dt_fixed': m.dt_fixed,
             'consecutive_failures': self.consecutive, 'max_retries': self.max_retries,
             'snapshot_ms': self.snapshot_ms,
             'snapshot_ms_mean': (self._snap_ms_sum / self.totals['snapshots']
                                  if self.totals['snapshots'] else None)}
        d.update({f'faults_{k}': v for k, v in self.counters.items()})
        d.update(self.totals)
        lf = self.last_fault
        d['last_fault'] = '' if lf is None else f'{lf.kind}: {lf.message}'
        d['last_fault_t'] = None if lf is None else lf.t
        return d


def from_config(twin, cfg):
    """A :class:`Supervisor` of ``twin`` from the ``supervisor.*`` values of a flat
    configuration, or None when supervisor.enabled is false (the node and the offline runner
    both build theirs here)."""
    if not cfg.get('supervisor.enabled', True):
        return None
    return Supervisor(twin, max_retries=cfg['supervisor.max_retries'],
                      dt_factor=cfg['supervisor.dt_factor'],
                      keep_every=cfg['supervisor.keep_every'],
                      restore_after=cfg['supervisor.restore_after'],
                      cfl_limit=cfg['supervisor.cfl_limit'],
                      ppe_factor=cfg['supervisor.ppe_factor'],
                      speed_factor=cfg['supervisor.speed_factor'])
