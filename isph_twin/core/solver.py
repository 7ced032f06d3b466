"""Stabilised ISPH time step (Asai, Aly, Sonoda & Sakai 2012, J. Appl. Math. 2012:139583).

One step from t^n to t^{n+1}:

1. neighbour list at r^n (cell list, :mod:`neighbours`);
2. porosity and resistance of each particle from the porous zones;
3. pass A: <rho^n>, number density, viscous Laplacian, renormalisation matrix;
4. predictor without pressure (viscosity, gravity, implicit Darcy-Forchheimer resistance),
   with the gravity potential's exact gradient taken analytically (:meth:`ISPH._split_gravity`);
5. free-surface detection (Dirichlet rows) and assembly of the PPE for the rest of the
   pressure, with the density-relaxation term alpha and the walls' Neumann condition;
6. preconditioned CG (multigrid, hierarchy reused, warm start from P^n);
7. corrector v^{n+1} = vhat - dt k grad P^{n+1} / rho0 (interior: the plain difference gradient,
   the adjoint of the PPE's divergence, so the pressure does no net work; free surface: the
   renormalised gradient with the walls' Neumann push, :func:`sph.corrector`), then
   r^{n+1} = r^n + dt v^{n+1};
8. velocity smoothing of the free-surface particles (:func:`sph.surface_xsph`), particle
   shifting and the wall guard (counted in the step's report).

The state is a set of plain arrays; the step is deterministic (every parallel loop is a gather).
"""

from dataclasses import dataclass
from dataclasses import field
import math
import time

import numpy as np
import scipy.sparse as sp

from . import neighbours
from . import sph
from .kernel import gradw_factor_np
from .kernel import lattice_number_density
from .kernel import SUPPORT
from .amgcg import CSRArrays
from .ppe import PressureSolver

# the closest a moving particle may come to a wall face, over dx: the wall guard's gap, which
# the bed guard also keeps (sph.wall_guard, sph.bed_guard)
WALL_GAP = 0.25
# a water particle in closed water (no free surface) with under this fraction of a full
# kernel's number density borders a void (ISPH.void_particles)
VOID_RATIO = 0.8


class SimulationDiverged(RuntimeError):
    """The state became non-finite or unphysical; the message says where and why, ``kind``
    what: 'nonfinite' (a velocity or pressure), 'out_of_bounds' (a particle left the domain)
    or 'diverged'."""

    def __init__(self, message, kind='diverged'):
        super().__init__(message)
        self.kind = kind


@dataclass
class State:
    """Particle state as contiguous arrays (SI units, x horizontal, z up)."""

    pos: np.ndarray                  # (N, 2) position [m]
    vel: np.ndarray                  # (N, 2) (Darcy) velocity [m/s]
    kind: np.ndarray                 # (N,) int8: sph.FLUID, WALL, SAND, SUSPENDED
    mass: np.ndarray                 # (N,) mass per unit width [kg/m]
    p: np.ndarray = None             # (N,) pressure [Pa]
    rho: np.ndarray = None           # (N,) summation density [kg/m^3]
    eps: np.ndarray = None           # (N,) porosity [-]
    ids: np.ndarray = None           # (N,) stable particle id (arrays get re-ordered)
    normal: np.ndarray = None        # (N, 2) wall normal, water -> wall (0: estimate it)
    t: float = 0.0
    step: int = 0

    def __post_init__(self):
        n = self.pos.shape[0]
        for name in ('pos', 'vel', 'kind', 'mass'):
            setattr(self, name, np.ascontiguousarray(getattr(self, name),
                                                     dtype=self.LAYOUT[name][1]))
        if self.p is None:
            self.p = np.zeros(n)
        if self.rho is None:
            self.rho = np.zeros(n)
        if self.eps is None:
            self.eps = np.ones(n)
        if self.ids is None:
            self.ids = np.arange(n, dtype=np.int64)
        if self.normal is None:
            self.normal = np.zeros((n, 2))

    @property
    def n(self):
        return self.pos.shape[0]

    # every per-particle array, declared once: (columns, dtype), 0 columns for a 1-D array;
    # the checkpoint's file checks read it (shape(name, n))
    LAYOUT = {'pos': (2, np.float64), 'vel': (2, np.float64), 'kind': (0, np.int8),
              'mass': (0, np.float64), 'p': (0, np.float64), 'rho': (0, np.float64),
              'eps': (0, np.float64), 'ids': (0, np.int64), 'normal': (2, np.float64)}
    FIELDS = tuple(LAYOUT)

    @classmethod
    def shape(cls, name, n):
        """The shape of the array ``name`` for ``n`` particles."""
        cols = cls.LAYOUT[name][0]
        return (n, cols) if cols else (n,)

    def permute(self, order):
        """Re-order (or, with a shorter index array, select) the particles. ``np.take`` along
        the first axis: the same arrays as ``a[order]``, but for the (N, 2) arrays about 7
        times faster (numpy 2.5's fancy indexing of a 2-D array: 33 against 4.5 us at 2,500
        particles), on every outlet removal and every multigrid rebuild's re-ordering."""
        order = np.asarray(order)
        if order.dtype == bool:
            order = np.flatnonzero(order)
        for name in self.FIELDS:
            setattr(self, name, np.take(getattr(self, name), order, axis=0))

    def append(self, pos, vel, kind, mass):
        """Add particles (pressure 0, porosity 1, no wall normal) with fresh ids."""
        pos = np.atleast_2d(np.asarray(pos, float))
        m = pos.shape[0]
        if m == 0:
            return
        first = int(self.ids.max()) + 1 if self.n else 0
        new = {'pos': pos, 'vel': np.broadcast_to(np.asarray(vel, float), (m, 2)),
               'kind': np.full(m, kind, np.int8), 'mass': np.broadcast_to(mass, (m,)),
               'p': np.zeros(m), 'rho': np.zeros(m), 'eps': np.ones(m),
               'ids': np.arange(first, first + m, dtype=np.int64), 'normal': np.zeros((m, 2))}
        for name in self.FIELDS:
            old = getattr(self, name)
            setattr(self, name, np.ascontiguousarray(
                np.concatenate([old, new[name].astype(old.dtype)])))

    def remove(self, mask):
        """Drop the particles where ``mask`` is true; returns the indices kept (in order)."""
        keep = np.nonzero(~np.asarray(mask, bool))[0]
        self.permute(keep)
        return keep


@dataclass
class StepInfo:
    dt: float
    ppe_iterations: int
    ppe_residual: float
    n_surface: int
    amg_setup: bool
    guarded: int = 0          # particles the wall guard moved back in front of a face
    timings: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    crossed: int = 0          # among them, particles found behind a face (a wall crossing)
    left: int = 0             # particles that left an open domain and were removed
    codes: tuple = ()         # machine-readable conditions of the step (STEP_CODES)


# StepInfo.codes: the PPE residual ended above 10 x solver.ppe_tol; a fixed dt above the CFL
# limit of the step (the warnings say the same in words)
STEP_CODES = ('ppe_not_converged', 'dt_over_cfl')


class ISPH:
    """The stabilised ISPH model on a :class:`State`.

    ``cfg`` has the typed ``solver``, ``porous`` and ``sand`` sections of the parameters
    (:func:`isph_twin.params.model_config`; the core reads no dotted keys). ``zones`` rows are
    porous rectangles (x0, x1, z0, z1, porosity, grain diameter). ``period_x`` > 0 makes x
    periodic on [x0, x0 + period_x), ``period_z`` > 0 z on [z0, z0 + period_z) (a doubly
    periodic box). ``bounds`` (x0, x1, z0, z1) is the domain: a moving particle beyond it makes
    the step raise :class:`SimulationDiverged`, or, with ``open_domain`` (a tank with an open
    top, a case with an outlet), is removed and counted in :attr:`StepInfo.left`, unless it
    left faster than ``escape_speed`` [m/s] (the case's physical bound on speed): that is a
    fault, not a splash, and raises as in a closed domain.
    """

    def __init__(self, state, cfg, zones=None, period_x=0.0, x0=0.0, bounds=None,
                 open_domain=False, escape_speed=math.inf, period_z=0.0, z0=0.0):
        if not all(hasattr(cfg, k) for k in ('solver', 'porous', 'sand')):
            raise TypeError('ISPH takes the typed configuration of '
                            'isph_twin.params.model_config(cfg), not a flat dict')
        self.state = state
        self.dx = float(cfg.solver.dx)
        self.h = cfg.solver.h_factor * self.dx
        self.rc = SUPPORT * self.h
        self.rho0 = float(cfg.solver.rho0)
        self.nu = float(cfg.solver.nu)
        self.sps_cs = float(cfg.solver.sps_cs)
        if self.sps_cs > 0.0 and self.nu <= 0.0:
            raise ValueError('solver.sps_cs > 0 (the eddy viscosity) needs solver.nu > 0')
        self.gx = float(cfg.solver.body_force_x)
        self.gz = -float(cfg.solver.gravity)
        self.alpha = float(cfg.solver.alpha)
        self.beta = float(cfg.solver.surface_beta)
        # below beta by at most 0.4 (its declared range; beta is at least 0.5)
        self.surface_ramp = float(cfg.solver.surface_ramp)
        self.eta2 = float(cfg.solver.eta2) * self.h ** 2
        self.noslip = cfg.solver.wall_bc == 'no_slip'
        self.clamp = bool(cfg.solver.clamp_negative_pressure)
        self.surface_xsph = float(cfg.solver.surface_xsph)
        self.shifting = float(cfg.solver.shifting)
        self.surface_offset = bool(cfg.solver.surface_offset)
        self.serial_below = int(cfg.solver.serial_below)
        self.dt_fixed = float(cfg.solver.dt)
        self.cfl = float(cfg.solver.cfl)
        self.dt_max = float(cfg.solver.dt_max)
        self._step_cfg = (self.dt_fixed, self.dt_max, self.cfl)     # as configured
        self._dt_over = ()
        self.gamma_p = float(cfg.porous.gamma_p)
        self.ergun_a = float(cfg.porous.ergun_a)
        self.ergun_b = float(cfg.porous.ergun_b)
        self.sand_eps = float(cfg.sand.porosity)
        self.sand_d = float(cfg.sand.grain_diameter)
        self.bed_gap = float(cfg.sand.water_gap)
        # boxes (x0, x1, z0, z1) that hold no free surface (a closed supply pipe, whose feed
        # rows leave a gap of up to a spacing under its cap): their water and feed particles
        # always get an unknown pressure
        self.no_surface = []
        # water particles bordering a void inside those boxes at the last step
        # (:meth:`void_particles`)
        self.voids = 0
        # constant-head reservoirs (x0, x1, z0, z1, head [m]): the feed particles (kind INLET,
        # fixed in place unless an inlet moves them) in the box are Dirichlet rows of the PPE at
        # the hydrostatic pressure of the head h, P = rho0 |g_z| (h - z)
        self.reservoirs = []
        self.bed_guarded = 0
        self.px = float(period_x)
        self.x0 = float(x0)
        self.pz = float(period_z)
        self.z0 = float(z0)
        self.bounds = bounds
        self.open_domain = bool(open_domain)
        self.escape_speed = float(escape_speed)
        self.zones = np.zeros((0, 6)) if zones is None else np.ascontiguousarray(zones, float)
        self.ppe = PressureSolver(cfg.solver.amg, cfg.solver.ppe_tol,
                                  int(cfg.solver.ppe_maxiter),
                                  int(cfg.solver.amg_rebuild_every))
        self.n0 = lattice_number_density(self.dx, self.h)
        self._nl_work = {}
        self._ppe_work = {}         # the PPE assembly's scratch arrays
        self.dref = self._lattice_diag()
        self._alloc()

    def _lattice_diag(self):
        """Diagonal of an interior PPE row on the initial lattice (scale of identity rows)."""
        m = int(math.ceil(self.rc / self.dx)) + 1
        ii, jj = np.meshgrid(np.arange(-m, m + 1), np.arange(-m, m + 1), indexing='ij')
        r = self.dx * np.hypot(ii, jj).ravel()
        r = r[(r > 0) & (r < self.rc)]
        v = self.dx ** 2
        return float(np.sum(-2.0 * v * v * gradw_factor_np(r, self.h) * r * r
                            / (r * r + self.eta2)))

    def _alloc(self):
        n = self.state.n
        self.numden = np.zeros(n)
        self.nfluid = np.zeros(n, np.int64)
        self.lapv = np.zeros((n, 2))
        self.linv = np.zeros((n, 4))
        self.linva = np.zeros((n, 4))
        self.vhat = np.zeros((n, 2))
        self.vstar = np.zeros((n, 2))
        self.plin = np.zeros(n)
        self.pbound = np.zeros(n)
        self.kcoef = np.ones(n)
        self.res_a = np.zeros(n)
        self.res_b = np.zeros(n)
        self.status = np.zeros(n, np.int8)
        self.rhs = np.zeros(n)
        self.div = np.zeros(n)
        self.gradp = np.zeros((n, 2))
        self.nrm = np.zeros((n, 2))
        self.shift = np.zeros((n, 2))
        self.gradc = np.zeros((n, 2))
        self.visc = np.ones(n)
        self.soft = np.zeros(n)
        self._pdir_zero = np.zeros(n)
        self.pdir = np.zeros(n)
        self._missing_normals = None

    # ------------------------------------------------------------------ time step limits
    def dt_limits(self):
        """Stable-step limits [s]: advective CFL, viscous and body force."""
        vmax = self.kernels.max_speed(self.state.vel, self.state.kind)
        lim = {}
        lim['cfl'] = self.cfl * self.h / vmax if vmax > 0 else math.inf
        # with the eddy viscosity, its largest value of this step (explicit viscous term)
        nu = self.nu * (float(self.visc.max()) if self.sps_cs > 0.0 and self.visc.size else 1.0)
        lim['viscous'] = 0.125 * self.h ** 2 / nu if nu > 0 else math.inf
        gmag = math.hypot(self.gx, self.gz)
        lim['force'] = 0.25 * math.sqrt(self.h / gmag) if gmag > 0 else math.inf
        return lim

    def choose_dt(self):
        """(dt, the smallest stable-step limit, warnings): the fixed step, or the adaptive one
        within dt_max; a fixed step above a limit is warned about (and noted for the step's
        ``codes``)."""
        lim = self.dt_limits()
        limit = min(lim.values())
        warnings = []
        over = []
        if self.dt_fixed > 0.0:
            dt = self.dt_fixed
            for name, v in lim.items():
                if dt > v:
                    warnings.append(f'fixed dt {dt:.3g} s exceeds the {name} limit {v:.3g} s')
                    over.append(name)
        else:
            dt = min(limit, self.dt_max)
        self._dt_over = tuple(over)
        return dt, limit, warnings

    @property
    def step_config(self):
        """The configured step: {'dt_fixed', 'dt_max', 'cfl'} (before any scaling)."""
        return dict(zip(('dt_fixed', 'dt_max', 'cfl'), self._step_cfg))

    def set_step_scale(self, scale, dt_base=None):
        """Scale the time step (fault recovery): a fixed step becomes scale x dt; an adaptive
        one gets the cap scale x ``dt_base`` (default: the configured dt_max) and the Courant
        number scale x cfl. ``scale`` 1 restores the configured step."""
        dt_fixed, dt_max, cfl = self._step_cfg
        scale = float(scale)
        if not 0.0 < scale <= 1.0:
            raise ValueError(f'step scale must be in (0, 1], got {scale!r}')
        if scale == 1.0:
            self.dt_fixed, self.dt_max, self.cfl = dt_fixed, dt_max, cfl
        elif dt_fixed > 0.0:
            self.dt_fixed = dt_fixed * scale
        else:
            self.dt_max = max(1e-9, (dt_max if dt_base is None else float(dt_base)) * scale)
            self.cfl = cfl * scale

    # ------------------------------------------------------------------ the step
    def add_particles(self, pos, vel, kind=sph.FLUID, mass=None):
        """Inject particles (inflow); the PPE hierarchy follows them
        (:meth:`PressureSolver.adapt`), each new row with the interpolation of the nearest
        particle already there."""
        mass = self.rho0 * self.dx ** 2 if mass is None else mass
        n = self.state.n
        self.state.append(pos, vel, kind, mass)
        st = self.state
        like = neighbours.nearest(st.pos[:n], np.ascontiguousarray(st.pos[n:]), self.rc)
        self._resized(np.arange(n), st.n - n, like)

    def remove_particles(self, mask):
        """Take particles out (outflow); the PPE hierarchy follows them."""
        if np.any(mask):
            self._resized(self.state.remove(mask), 0)

    def _resized(self, keep=None, added=0, like=None):
        """The particle arrays changed size: new work arrays; the PPE hierarchy adapts to the
        kept rows ``keep`` plus ``added`` new ones (``like``: the old row each copies, or
        None), or (``keep`` None) is rebuilt."""
        self._alloc()
        if keep is None:
            self.ppe.invalidate()
        else:
            self.ppe.adapt(keep, added, like)

    def state_dict(self, with_ppe=False):
        """What evolves in the model (state protocol): the particle arrays (the arrays
        themselves; copy to keep them), time and step, the bed-guard counter, and with
        ``with_ppe`` the pressure solver's counters and hierarchy
        (:meth:`PressureSolver.state_dict`)."""
        st = self.state
        d = {'state': {name: getattr(st, name) for name in State.FIELDS},
             't': float(st.t), 'step': int(st.step), 'bed_guarded': int(self.bed_guarded)}
        if with_ppe:
            d['ppe'] = self.ppe.state_dict(st.n)
        return d

    def load_state_dict(self, d):
        """Take a :meth:`state_dict` (copies its arrays). Without ``ppe`` in it (or with a
        hierarchy that is not stored) the PPE hierarchy is set up again at the next step;
        ValueError when a stored hierarchy does not fit."""
        st = State(**{name: np.array(v, copy=True) for name, v in d['state'].items()},
                   t=float(d['t']), step=int(d['step']))
        ppe = d.get('ppe')
        hier = self.ppe.hierarchy_from(ppe, st.n) if ppe else None
        self.state = st
        self._alloc()
        self._missing_normals = None
        self.voids = 0
        self.bed_guarded = int(d.get('bed_guarded', 0))
        if hier is not None:
            self.ppe.load_state_dict(ppe, st.n, hierarchy=hier)
        else:
            self.ppe.invalidate()

    @property
    def has_bed(self):
        """Any fixed porous particles (bed sand, rock)?"""
        k = self.state.kind
        return bool(np.any((k == sph.SAND) | (k == sph.ROCK)))

    def void_particles(self):
        """Water particles inside the ``no_surface`` boxes whose number density at the last
        step was below :data:`VOID_RATIO` n0 (counted in the step, from the density pass, so
        that particles added or removed after it do not hide them). There the water has no
        free surface, and every neighbour (water, wall, bed) counts in the number density, so
        a particle short of a fifth of its kernel borders a void: closed water that has
        opened a cavity, which the projection cannot close and which fed the blow-up of the
        pipeline case at D/dx = 20 (README, "A void in the closed channel"). 0 before the
        first step and after a state is loaded."""
        return self.voids

    def _in_no_surface(self):
        """Which particles lie inside one of the ``no_surface`` boxes (x0, x1, z0, z1)."""
        x, z = self.state.pos[:, 0], self.state.pos[:, 1]
        inside = np.zeros(self.state.n, dtype=bool)
        for x0, x1, z0, z1 in self.no_surface:
            inside |= (x > x0) & (x < x1) & (z > z0) & (z < z1)
        return inside

    def _reorder(self):
        order = neighbours.cell_order(self.state.pos, self.rc, self.px, self.x0, self.bounds,
                                      self.pz, self.z0)
        self.state.permute(order)
        if self.lapv.shape[0] != self.state.n:
            self._alloc()
        self._missing_normals = None
        self.ppe.invalidate()

    @property
    def kernels(self):
        """The numba passes for the current size: :mod:`sph` itself, or below
        ``solver.serial_below`` particles its one-thread copies (``sph.SERIAL``, the same
        results)."""
        return sph.SERIAL if self.state.n < self.serial_below else sph

    def step(self, dt=None):
        st = self.state
        k = self.kernels
        tm = {}
        t0 = time.perf_counter()
        if self.ppe.needs_rebuild:
            self._reorder()
        # walls, bed and inlet rows sit on a lattice (the scan suits them differently)
        regular = (st.kind != sph.FLUID) & (st.kind != sph.SUSPENDED)
        start, nbr, _ = neighbours.neighbour_list(st.pos, self.rc, self.px, self.x0,
                                                  extent=self.bounds, work=self._nl_work,
                                                  pz=self.pz, z0=self.z0,
                                                  serial=k is sph.SERIAL, regular=regular)
        t1 = time.perf_counter()
        tm['neighbours'] = t1 - t0
        if self.zones.shape[0] or (self.sand_eps < 1.0 and np.any(st.kind == sph.SAND)):
            k.porous_update(st.pos, st.kind, self.zones, self.nu, self.ergun_a, self.ergun_b,
                            st.eps, self.res_a, self.res_b, self.sand_eps, self.sand_d)
        self._start, self._nbr = start, nbr
        self._normals(start, nbr)
        # the pairs' kernel gradient factors, from the density pass for the PPE and corrector
        gpair = neighbours.scratch(self._ppe_work, 'gpair', (nbr.shape[0],), np.float64)
        visc = None
        if self.sps_cs > 0.0:
            k.eddy_viscosity(st.pos, st.vel, st.kind, st.mass, start, nbr, self.h, self.px,
                             self.rho0, (self.sps_cs * self.dx) ** 2, self.nu,
                             self.beta * self.n0, self.visc, self.pz)
            visc = self.visc
        k.density_pass(st.pos, st.vel, st.kind, st.mass, self.nrm, start, nbr, self.h,
                       self.dx, self.px, self.rho0, self.eta2, self.noslip, st.rho,
                       self.numden, self.nfluid, self.lapv, self.linv, self.linva, self.pz,
                       self.gradc if self.surface_offset else None, visc, gpair)
        warnings = []
        self._dt_over = ()
        if dt is None:
            dt, _, warnings = self.choose_dt()
        k.predictor(st.kind, st.vel, self.lapv, st.eps, self.res_a, self.res_b, self.nu,
                    self.gamma_p, self.gx, self.gz, dt, self.vhat, self.kcoef)
        n_surf = k.classify(st.kind, self.numden, self.nfluid, self.n0, self.beta,
                            self.status)
        if self.no_surface:
            box = self._in_no_surface()
            self.voids = int(np.count_nonzero(
                box & (st.kind == sph.FLUID) & (self.numden < VOID_RATIO * self.n0)))
            inside = (self.status == sph.DIRICHLET) & box
            if inside.any():
                self.status[inside] = sph.ACTIVE
                n_surf -= int(np.count_nonzero(inside))
        if self.reservoirs:
            n_surf += self._reservoir_rows()
        soft = None
        if self.surface_ramp > 0.0:
            k.surface_ramp(st.kind, self.numden, self.nfluid, self.status, self.n0, self.beta,
                           self.surface_ramp, self.soft)
            soft = self.soft
        n = st.n
        indptr = start + np.arange(n + 1, dtype=np.int32)
        nnz = int(indptr[-1])
        # the rows' slots, reused between steps (packed into the matrix below)
        indices = neighbours.scratch(self._ppe_work, 'indices', (nnz,), np.int32)
        data = neighbours.scratch(self._ppe_work, 'data', (nnz,), np.float64)
        rowlen = neighbours.scratch(self._ppe_work, 'rowlen', (n,), np.int64)
        nonfinite = neighbours.scratch(self._ppe_work, 'nonfinite', (n,), np.int64)
        pdir = self._surface_pressure()
        plin, vpred, pbound = self._split_gravity(dt, pdir)
        k.assemble_ppe(st.pos, st.kind, st.mass, start, nbr, self.status, vpred,
                       self.kcoef, self.numden, st.eps, self.nrm, self.h, self.px, self.rho0,
                       self.n0, self.eta2, self.alpha, dt, self.dref, indptr, indices, data,
                       rowlen, nonfinite, self.rhs, self.div, pbound, self.pz, soft, gpair)
        b = self.rhs
        # the rows' nonzeros packed into the arrays the numba CG reads
        A = CSRArrays.from_rows(indptr, rowlen, indices, data, nonfinite)
        if n_surf == 0:
            # closed or periodic domain: pressure defined up to a constant; pin it weakly
            active = self.status == sph.ACTIVE
            b = self._compatible_rhs(b, active)
            A = A.scipy() + sp.diags(np.where(active, 1e-8 * self.dref, 0.0), format='csr')
        t2 = time.perf_counter()
        tm['assembly'] = t2 - t1
        solved = self.status == sph.ACTIVE
        if soft is not None:
            solved |= soft > 0.0
        x0 = np.where(solved, st.p - plin, 0.0)
        p, iters, res, did_setup = self.ppe.solve(A, b, x0)
        t3 = time.perf_counter()
        tm['solve'] = t3 - t2
        p += plin
        if self.clamp:
            np.maximum(p, 0.0, out=p)
        st.p[:] = p
        k.corrector(st.pos, st.kind, st.mass, start, nbr, self.status, st.p, self.vhat,
                    self.kcoef, self.linv, self.linva, self.nrm, self.h, self.px, self.rho0,
                    dt, st.vel, self.gradp, plin, *self._split_force(), self.pz, gpair)
        k.wall_pressure(st.pos, st.kind, start, nbr, self.status, p, self.h, self.px,
                        self.rho0, self.gx, self.gz, st.p, self.pz)
        if self.surface_xsph > 0.0:
            k.surface_xsph(st.pos, st.vel, st.kind, st.mass, start, nbr, self.status, self.h,
                           self.px, self.rho0, self.surface_xsph, self.pz)
        k.advect(st.pos, st.vel, st.kind, dt, self.px, self.x0, self.pz, self.z0)
        if self.shifting > 0.0:
            k.shift_particles(st.pos, st.vel, st.kind, st.mass, start, nbr, self.status, self.h,
                              self.px, self.x0, self.rho0, dt, self.shifting, self.dx,
                              self.shift, self.pz, self.z0)
        # the guard tests the walls' geometric faces only: the normal estimated from the water
        # for a particle on a convex corner's diagonal (solid_box gives those none) is fine for
        # the Neumann condition but would put water passing beside the corner "behind" it
        guarded, crossed = k.wall_guard(st.pos, st.vel, st.kind, start, nbr, st.normal,
                                        self.dx, WALL_GAP * self.dx, self.px, self.pz)
        if crossed:
            warnings.append(f'{crossed} particle(s) had crossed a wall face; the wall guard '
                            'moved them back')
        elif guarded:
            warnings.append(f'wall guard moved {guarded} particles back in front of a wall')
        if self.has_bed:
            self.bed_guarded = k.bed_guard(st.pos, st.vel, st.kind, start, nbr,
                                           self.bed_gap * self.dx, self.h, self.px, self.pz,
                                           st.normal, self.dx, WALL_GAP * self.dx)
        st.t += dt
        st.step += 1
        self._check(res)
        left = self._check_bounds()
        if left:
            warnings.append(f'{left} particle(s) left the open domain {self.bounds} and were '
                            'removed')
        tm['rest'] = time.perf_counter() - t3
        codes = ('dt_over_cfl',) if 'cfl' in self._dt_over else ()
        if res > self.ppe.tol * 10:
            warnings.append(f'PPE did not converge: residual {res:.2e} after {iters} iterations')
            codes += ('ppe_not_converged',)
        return StepInfo(dt, iters, res, int(n_surf), did_setup, int(guarded), tm, warnings,
                        int(crossed), left, codes)

    def _compatible_rhs(self, b, active):
        """The right-hand side of a closed (or periodic) domain's PPE made compatible with its
        pure-Neumann matrix, whose rows sum to zero: the excess sum(b) over the unknown rows (the
        net divergence and density deficit that the closed volume cannot take up) is taken out
        of the rows of the water, which can move, uniformly, and not out of the rows of the bed
        sand and rock, whose skeleton is fixed. Spread over every row, as a plain mean
        subtraction does, it was a uniform sink in the pore water of a closed bed, and the pore
        pressure drifted along a parabola that grew over the run (the pipeline channel: head at
        the closed bottom of the bed -2 cm at 5 s, +2 cm during the ramp)."""
        st = self.state
        b = b.copy()
        water = active & ((st.kind == sph.FLUID) | (st.kind == sph.SUSPENDED))
        if not water.any():
            water = active
        b[water] -= b[active].sum() / max(1, int(np.count_nonzero(water)))
        return b

    def _split_gravity(self, dt, pdir):
        """(P_g, v*, Dirichlet values of P - P_g) for the PPE.

        The pressure is split as P = P_g + P' with the linear body-force potential
        P_g = rho0 g . r: its gradient is rho0 g exactly, so the predictor takes it
        analytically, v* = vhat - dt k g, the PPE solves for P' only, and the corrector adds it
        back exactly (interior rows; the renormalised gradient of the surface rows is exact for
        linear fields).
        Still water then has P' = constant, an exact discrete solution whatever the particle
        disorder; without the split the PPE's compact Laplacian, which is not the divergence of
        the gradient (approximate projection), met the whole hydrostatic pressure on a
        disordered lattice and left a spurious divergence of order dt g on every step (the
        still tank's particles drifted and its surface broke up). Along a periodic direction the
        potential is not periodic and stays in the predictor."""
        st = self.state
        gx, gz = self._split_force()
        if gx == 0.0 and gz == 0.0:
            return self._pdir_zero, self.vhat, pdir
        plin, vstar, pbound = self.plin, self.vstar, self.pbound
        self.kernels.split_gravity(st.pos, st.kind, self.vhat, self.kcoef, self.rho0, gx, gz, dt,
                                   pdir, plin, vstar, pbound)
        return plin, vstar, pbound

    def _split_force(self):
        """The body force (gx, gz) whose potential :meth:`_split_gravity` takes out of the
        PPE."""
        return (self.gx if self.px <= 0.0 else 0.0), (self.gz if self.pz <= 0.0 else 0.0)

    def _normals(self, start, nbr):
        """Wall normals: the static ones of the geometry; estimated from the water for walls
        built without them."""
        st = self.state
        k = self.kernels
        if self._missing_normals is None:
            # walls are static: the mask only changes when particles are re-ordered or resized
            missing = (st.kind == sph.WALL) & ~st.normal.any(axis=1)
            self._missing_normals = (missing, bool(missing.any()))
        missing, any_missing = self._missing_normals
        if any_missing:
            k.fill_normals(st.pos, st.kind, start, nbr, self.h, self.px, st.normal, missing,
                           self.nrm, self.pz)
        else:
            self.nrm[:] = st.normal

    def _surface_pressure(self):
        """Dirichlet values of the free-surface rows: 0 at the particle centres, or with
        ``solver.surface_offset`` the hydrostatic pressure half a spacing below an upward-facing
        surface (:func:`sph.surface_pressure`), because the water surface lies dx/2 beyond the
        outermost particle centres; and the feed rows of the :attr:`reservoirs` (made Dirichlet
        here) at their heads' pressure."""
        if not self.surface_offset:
            pdir = self._pdir_zero
        else:
            # the colour gradient was summed in the density pass
            self.kernels.surface_values(self.status, self.gradc, self.rho0, abs(self.gz),
                                        self.dx, self.pdir)
            pdir = self.pdir
        if self.reservoirs:
            st = self.state
            pdir = pdir.copy()
            for idx, head in self._reservoir_idx:
                pdir[idx] = self.rho0 * abs(self.gz) * (head - st.pos[idx, 1])
        return pdir

    def _reservoir_rows(self):
        """Make the feed rows of the :attr:`reservoirs` Dirichlet rows; returns how many
        rows changed to Dirichlet."""
        st = self.state
        feed = st.kind == sph.INLET
        self._reservoir_idx = []
        added = 0
        for x0, x1, z0, z1, head in self.reservoirs:
            idx = np.nonzero(feed & (st.pos[:, 0] > x0) & (st.pos[:, 0] < x1)
                             & (st.pos[:, 1] > z0) & (st.pos[:, 1] < z1))[0]
            added += int(np.count_nonzero(self.status[idx] != sph.DIRICHLET))
            self.status[idx] = sph.DIRICHLET
            self._reservoir_idx.append((idx, float(head)))
        return added

    def _check(self, res):
        st = self.state
        if not (np.isfinite(st.vel).all() and np.isfinite(st.p).all() and math.isfinite(res)):
            bad = np.nonzero(~np.isfinite(st.vel).all(axis=1) | ~np.isfinite(st.p))[0]
            where = st.pos[bad[0]] if bad.size else None
            raise SimulationDiverged(
                f'non-finite velocity or pressure at step {st.step}, t = {st.t:.6g} s '
                f'({bad.size} particles, first near {where})', kind='nonfinite')

    def _check_bounds(self):
        """Moving particles beyond ``bounds``: removed (open domain; returns how many) or a
        divergence (closed domain)."""
        out = self._outside() if self.bounds is not None else None
        if out is None or not out.any():
            return 0
        st = self.state
        n = int(np.count_nonzero(out))
        speed = np.hypot(st.vel[out, 0], st.vel[out, 1])
        if self.open_domain and speed.max() <= self.escape_speed:
            self.remove_particles(out)
            return n
        fast = '' if not self.open_domain else \
            f' at up to {speed.max():.3g} m/s (beyond the bound {self.escape_speed:.3g} m/s)'
        raise SimulationDiverged(
            f'{n} particle(s) left the domain {self.bounds}{fast} at step {st.step}, '
            f't = {st.t:.6g} s', kind='out_of_bounds')

    def particles_outside(self):
        """Number of mobile particles outside ``bounds`` (x0, x1, z0, z1), if given."""
        if self.bounds is None:
            return 0
        return int(np.count_nonzero(self._outside()))

    def _outside(self):
        x0, x1, z0, z1 = self.bounds
        st = self.state
        m = (st.kind == sph.FLUID) | (st.kind == sph.SUSPENDED)
        x, z = st.pos[:, 0], st.pos[:, 1]
        return m & ((x < x0) | (x > x1) | (z < z0) | (z > z1))
