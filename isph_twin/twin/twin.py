"""The twin: a scour case behind one small interface that the ROS node, the bag driver and
the offline runner share. Plain numpy; no ROS, MCAP or Rerun here.

    tw = Twin(cfg)                 # flat dict over isph_twin.params.PARAMS, case vertical_jet
                                   # or seawall_overflow
    tw.set_inflow(vx, vy, vz)      # or tw.set_water_level(z): ValueError(reason) when invalid
    tw.check_input(kind, values)   # the same check, applying nothing
    rep = tw.step()                # one time step, or one idle interval when nothing flows
    tw.scour(), tw.bed_profile(), tw.particles(), tw.geometry()
    snap = tw.snapshot(); tw.restore(snap); tw.reset()

Only the input named by :attr:`Twin.forcing_kind` drives the model; the other one is checked
and otherwise ignored (the caller records it).
"""

import copy
from dataclasses import dataclass
from dataclasses import field
import time

import numpy as np

from isph_twin import params
# the module, not its build: a Twin built after a test patched cases.build (and undid it) must
# not keep the patched function (the import-time name did, and broke later runs in one session)
from isph_twin import cases
from isph_twin.core.loads import LOAD_KEYS
from isph_twin.core.loads import Peaks
from isph_twin.twin.forcing import check_input

SCOUR_CASES = ('vertical_jet', 'seawall_overflow', 'pipeline_scour')


@dataclass
class TwinStep:
    """What :meth:`Twin.step` did."""

    dt: float
    idle: bool
    ppe_iterations: int
    ppe_residual: float
    n_particles: int
    wall_s: float
    warnings: list = field(default_factory=list)
    bed: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    codes: tuple = ()                   # StepInfo.codes (isph_twin.core.solver.STEP_CODES)
    n_surface: int = 0                  # free-surface (Dirichlet) rows of the PPE
    amg_setup: bool = False             # the multigrid hierarchy was set up in this step
    guarded: int = 0                    # wall-guard corrections
    crossed: int = 0                    # among them, wall crossings
    left: int = 0                       # particles that left an open domain


def twin_config(cfg):
    """Defaults overlaid with ``cfg`` and validated; the case must be a scour case."""
    values = params.defaults()
    values.update(params.validate(dict(cfg)))
    if values['case'] not in SCOUR_CASES:
        raise ValueError(f'the twin runs a scour case ({", ".join(SCOUR_CASES)}), not '
                         f'{values["case"]!r}')
    return values


class Twin:
    """A scour case with a stable interface (see the module docstring)."""

    def __init__(self, cfg):
        self.cfg = twin_config(cfg)
        from isph_twin.core.probes import parse_points
        try:
            self.probe_points = parse_points(self.cfg['probes.points'])
        except ValueError as e:
            raise ValueError(f'probes.points: {e}') from None
        self._build()

    def _build(self):
        self.case = cases.build(self.cfg['case'], self.cfg)
        self.steps = 0
        self.idle_steps = 0
        # the extremes of the load and seepage outputs, sampled after every step and, at the
        # first step (steps == 0), before it with the input then in force (not at the build,
        # whose input is the configuration's, not the run's): an output, not state, but a
        # rollback (restore) takes them back with the state
        self.load_peaks = Peaks(LOAD_KEYS)

    # ------------------------------------------------------------------ properties
    @property
    def forcing_kind(self):
        return self.case.forcing_kind

    @property
    def t(self):
        return float(self.case.t)

    @property
    def dx(self):
        return float(self.case.model.dx)

    @property
    def info(self):
        return dict(self.case.info)

    # ------------------------------------------------------------------ inputs
    def check_input(self, kind, values):
        """The input ``values`` (1 number for a water level, 3 for an inflow) as floats if this
        twin's case could take them (the case checks both kinds, also the one that does not
        drive it); ValueError naming the reason otherwise. Applies nothing."""
        v = check_input(kind, values)
        self.case.check_input(kind, v)
        return v

    def set_inflow(self, vx, vy, vz):
        """Inflow velocity [m/s] at the inlet; applied when the case is driven by inflow."""
        v = self.check_input('inflow', (vx, vy, vz))
        if self.forcing_kind == 'inflow':
            self.case.set_inflow(*v)

    def set_water_level(self, z):
        """Sea-side water level [m above the model datum]; applied when it drives the case."""
        (z,) = self.check_input('water_level', (z,))
        if self.forcing_kind == 'water_level':
            self.case.set_water_level(z)

    def drive_value(self):
        """The driving input now (jet speed [m/s], water level [m] or crest inflow [m/s])."""
        return float(self.case.drive_value())

    # ------------------------------------------------------------------ stepping
    def step(self, idle_until=None):
        """Advance one step; raises SimulationDiverged when the model diverges.
        ``idle_until``: where an idle jump (nothing flows) may end at the latest, e.g. the
        input clock of a paced node (:meth:`ScourCase.step`)."""
        t0 = time.perf_counter()
        if self.steps == 0:
            self.load_peaks.add(self.t, self.case.loads())
        r = self.case.step(idle_until=idle_until)
        self.load_peaks.add(self.t, self.case.loads())
        self.steps += 1
        self.idle_steps += bool(r.idle)
        return TwinStep(float(r.dt), bool(r.idle), int(r.ppe_iterations),
                        float(r.ppe_residual), int(self.case.state.n),
                        time.perf_counter() - t0, list(r.warnings), dict(r.bed),
                        dict(r.timings), tuple(r.codes), int(r.n_surface),
                        bool(r.amg_setup), int(r.guarded), int(r.crossed), int(r.left))

    def advance_to(self, t_end, max_wall_s=None):
        """Step until t >= t_end (or the wall-clock budget is spent); returns the steps."""
        out = []
        t0 = time.perf_counter()
        while self.t < t_end:
            out.append(self.step())
            if max_wall_s is not None and time.perf_counter() - t0 > max_wall_s:
                break
        return out

    # ------------------------------------------------------------------ outputs
    def scour(self):
        s = self.case.bed.scour()
        s['t'] = self.t
        return s

    def bed_profile(self):
        """(x, zb, zb0) [m]: column centres, current bed top, initial bed top."""
        x, zb, zb0 = self.case.bed.profile()
        return np.asarray(x, float), np.asarray(zb, float), np.asarray(zb0, float)

    def particles(self):
        """Copies of the particle arrays: pos (N, 2) [x, z], vel (N, 2), p (N,), kind (N,)
        (0 water, 1 wall, 2 bed sand, 3 suspended sand, 4 rock, 5 inlet feed)."""
        st = self.case.state
        return {'pos': st.pos.copy(), 'vel': st.vel.copy(), 'p': st.p.copy(),
                'kind': st.kind.astype(np.uint8)}

    def observe(self):
        """The case's observed scalars (:meth:`ScourCase.observe`: scour, seepage and, for the
        seawall, the wall load) and the probes' gauge pressures as probe_0, probe_1, ...
        [Pa]."""
        out = dict(self.case.observe())
        out.update({f'probe_{k}': float(v) for k, v in enumerate(self.probe_pressure())})
        return out

    def probe_pressure(self):
        """Gauge pressure [Pa] at the points of probes.points
        (:func:`isph_twin.core.probes.probe_pressure`)."""
        from isph_twin.core.probes import probe_pressure
        return probe_pressure(self.case.model, self.probe_points)

    def geometry(self):
        """Static polylines of the structure (tank, nozzle, seawall), (M, 2) arrays."""
        return [np.asarray(g, float) for g in self.case.geometry()]

    def geometry_names(self):
        return [name for name, _ in self.case.geometry_lines]

    def sand_balance(self):
        """Grains now (bed + suspended + exported) against the initial count."""
        bed = self.case.bed
        return {'initial': bed.n_initial, 'now': bed.n_total(), 'suspended': bed.n_suspended(),
                'exported': bed.exported}

    # ------------------------------------------------------------------ state handling
    def reset(self):
        """Back to the initial state (same configuration)."""
        self._build()

    def state_dict(self, with_ppe=False):
        """Everything that evolves (state protocol): the case's tree and the step counters.
        The arrays are the live ones; :meth:`snapshot` copies them."""
        return {'case': self.case.state_dict(with_ppe), 'steps': int(self.steps),
                'idle_steps': int(self.idle_steps)}

    def load_state_dict(self, d):
        """Take a :meth:`state_dict` (arrays are copied; ValueError for one that does not fit
        this twin's case)."""
        self.case.load_state_dict(d['case'])
        self.steps, self.idle_steps = int(d['steps']), int(d['idle_steps'])

    def snapshot(self):
        """An in-memory copy of everything that evolves (:meth:`state_dict`, deep-copied; the
        PPE hierarchy is not kept and is set up again after a restore), and of the load peaks
        (the steps after the snapshot are taken back with the state)."""
        snap = copy.deepcopy(self.state_dict())
        snap['load_peaks'] = self.load_peaks.state_dict()
        return snap

    def restore(self, snap):
        """Return to a :meth:`snapshot`."""
        self.load_state_dict(snap)
        if 'load_peaks' in snap:
            self.load_peaks.load_state_dict(snap['load_peaks'])
