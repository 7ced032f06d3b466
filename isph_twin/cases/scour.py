"""Scour cases: a plane vertical jet on a sand bed (Akashi & Saito 1980, seed section 3.2) and
the overflow of a seawall onto a sand ground (the application). Each is a model
(:class:`isph_twin.core.solver.ISPH`), an erodible bed (:class:`isph_twin.core.sand.SandBed`),
an inflow and an outlet, driven by one scalar input (the jet's inflow speed or the sea-side
water level) and stepped by :meth:`ScourCase.step`.

Coordinates: x horizontal, z up, metres; z = 0 is the initial bed surface (vertical jet) or
the landward ground (seawall).
"""

from dataclasses import dataclass
from dataclasses import field
import math

import numpy as np

from ..core import boundaries
from ..core import geometry as geo
from ..core import loads
from ..core import sph
from ..core.health import Limit
from ..core.sand import SandBed
from ..core.scour import pipeline_onset_velocity
from ..core.solver import ISPH
from ..core.solver import State
from ..core.statedict import scalar_vars
from ..params import model_config

# the limit on water particles bordering a void in closed water, as a fraction of the water
# (ScourCase.limits; README "A void in the closed channel")
VOID_FRACTION = 5e-4
# the fewest particle rows through which the model carries a gap flow under a pipe (one row
# carries none): the onset's tunnel is never thinner
ONSET_MIN_ROWS = 3


@dataclass
class ScourStep:
    """What one call of :meth:`ScourCase.step` did."""

    dt: float
    idle: bool
    ppe_iterations: int = 0
    ppe_residual: float = 0.0
    n_surface: int = 0
    amg_setup: bool = False
    guarded: int = 0
    n_particles: int = 0
    timings: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    bed: dict = field(default_factory=dict)
    crossed: int = 0
    left: int = 0
    codes: tuple = ()                    # StepInfo.codes of the ISPH step


def _state(parts, dx, rho0):
    """State from (positions, kind, normals or None) parts."""
    pos = np.concatenate([p for p, _, _ in parts])
    kind = np.concatenate([np.full(p.shape[0], k, np.int8) for p, k, _ in parts])
    normal = np.concatenate([np.zeros_like(p) if n is None else n for p, _, n in parts])
    mass = np.full(pos.shape[0], rho0 * dx * dx)
    return State(pos, np.zeros_like(pos), kind, mass, normal=normal)


def _outside(points, boxes, margin):
    """Mask of points outside every (x0, x1, z0, z1) box grown by ``margin``."""
    keep = np.ones(points.shape[0], bool)
    for x0, x1, z0, z1 in boxes:
        keep &= ~((points[:, 0] > x0 - margin) & (points[:, 0] < x1 + margin)
                  & (points[:, 1] > z0 - margin) & (points[:, 1] < z1 + margin))
    return keep


class ScourCase:
    """Common stepping of the scour cases: forcing -> ISPH step -> inflow, outlet, bed."""

    name = None
    forcing_kind = None          # 'inflow' or 'water_level'
    allows_dry = False           # may start without water

    def __init__(self, cfg, model, bed, outlet, geometry, info):
        self.cfg = cfg
        self.model = model
        self.bed = bed
        self.outlet = outlet                 # (x0, x1, z0, z1): mobile particles outside go
        self.geometry_lines = geometry       # list of (name, (M, 2) polyline)
        self.info = info
        self.idle_speed = float(cfg['idle_speed'])
        self.idle_interval = float(cfg['idle_interval'])
        self.removed_water = 0
        self.idle_time = 0.0

    def state_dict(self, with_ppe=False):
        """What evolves in the case (state protocol): its scalar attributes (inputs, counters)
        and the state dicts of its model, inlet and bed."""
        return {'scalars': scalar_vars(self), 'model': self.model.state_dict(with_ppe),
                'inlet': self.inlet.state_dict(), 'bed': self.bed.state_dict()}

    def load_state_dict(self, d):
        """Take a :meth:`state_dict` (arrays are copied)."""
        mine = type(self.inlet).__name__
        if d['inlet']['class'] != mine:
            raise ValueError(f'a {d["inlet"]["class"]} inlet does not fit this case\'s {mine}')
        self.model.load_state_dict(d['model'])
        self.inlet.load_state_dict(d['inlet'])
        self.bed.load_state_dict(d['bed'])
        vars(self).update(d['scalars'])

    def check_input(self, kind, values):
        """ValueError naming the reason if this case cannot take ``values`` as its ``kind``
        input (3 components for an inflow, 1 for a water level); applies nothing."""
        if kind == 'inflow':
            for name, v in zip('xyz', values):
                if not math.isfinite(v):
                    raise ValueError(f'inflow {name} component is not finite ({v!r})')
        elif kind == 'water_level':
            (z,) = values
            if not (isinstance(z, (int, float)) and math.isfinite(z)) or abs(z) > 100.0:
                raise ValueError(f'water level must be finite, within +-100 m; got {z!r}')

    # -- to be provided by the cases
    def _apply_forcing(self):
        """Set the inflow for the current time (ramped at the start)."""
        raise NotImplementedError

    def demand(self):
        """Volume flux per unit width [m^2/s] the input asks for (before the start ramp)."""
        raise NotImplementedError

    def _after_step(self, dt):
        raise NotImplementedError

    # -- common
    @property
    def state(self):
        return self.model.state

    @property
    def t(self):
        return self.model.state.t

    def is_idle(self, flux):
        """No inflow and nothing moving faster than idle_speed: the state cannot change."""
        if flux > 0.0 or self.idle_speed <= 0.0:
            return False
        return sph.max_speed(self.state.vel, self.state.kind) < self.idle_speed

    def step(self, idle_until=None):
        """One ISPH step and the bed update, or, when nothing can change (:meth:`is_idle`),
        one idle jump of ``idle_interval``; ``idle_until`` (a simulated time ahead of ``t``)
        shortens that jump to end there, so a twin paced by a clock does not run ahead of it
        by up to one interval and then trail it by as much."""
        self._apply_forcing()
        st = self.model.state
        if self.is_idle(self.demand()):
            jump = self.idle_interval
            if idle_until is not None and idle_until > st.t:
                jump = min(jump, idle_until - st.t)
            st.t += jump
            self.idle_time += jump
            return ScourStep(jump, True, n_particles=st.n)
        info = self.model.step()
        self._after_step(info.dt)
        counts = self.bed.update(info.dt)
        # the outlet comes last: the bed update reads the step's neighbour list, whose indices
        # a removal would shift (the PPE hierarchy follows a removal without a new setup)
        w, s = boundaries.remove_outside_counted(self.model, *self.outlet)
        self.removed_water += w
        self.bed.exported += s
        return ScourStep(info.dt, False, info.ppe_iterations, info.ppe_residual, info.n_surface,
                         info.amg_setup, info.guarded, self.model.state.n, info.timings,
                         info.warnings, counts, info.crossed, info.left, info.codes)

    @property
    def limits(self):
        """What water in this case cannot do (:mod:`isph_twin.core.health`): move faster than
        twice the free-fall speed over the height of the domain box, and, where the model has
        closed water (``no_surface`` boxes), border a void
        (:meth:`isph_twin.core.solver.ISPH.void_particles`)."""
        b = self.model.bounds
        g = abs(self.model.gz)
        bound = 2.0 * math.sqrt(2.0 * g * (b[3] - b[2])) if b is not None and g > 0 else math.inf
        limits = [Limit('max_speed', bound,
                        what='twice the free-fall speed over the height of the domain')]
        if self.model.no_surface:
            # closed water (the pipeline's channel, a jet's supply pipe) opens no void: at
            # most VOID_FRACTION of the water particles (and at least 2) may border one
            n = int(np.count_nonzero(self.state.kind == sph.FLUID))
            limits.append(Limit('void_particles', max(2.0, VOID_FRACTION * n),
                                what='water particles bordering a void in closed water'))
        return limits

    def observe(self, model=None):
        sc = self.bed.scour()
        return {'max_speed': sph.max_speed(self.state.vel, self.state.kind),
                'max_depth': sc['max_depth'], 'x_at_max': sc['x_at_max'],
                'max_ridge': sc['max_ridge'], 'bottom_reached': float(sc['bottom_reached']),
                'suspended': self.bed.n_suspended(),
                'sand_grains': self.bed.n_total(), 'drive': self.drive_value(),
                'flux': self.current_flux(), 'bed_velocity_ratio': self.bed.last_ratio,
                **self.loads(), **self._voids()}

    def _voids(self):
        """``void_particles`` where the model has closed water (``no_surface`` boxes)."""
        return {'void_particles': float(self.model.void_particles())} if self.model.no_surface \
            else {}

    def loads(self):
        """The load and seepage outputs (names in :data:`isph_twin.core.loads.LOAD_KEYS`) the
        case has: the piping outputs of :meth:`piping` here, the wall load too in the seawall
        case. Cheap enough (0.2 ms for the seawall twin) to be sampled after every step, so
        their extremes are the step's, not the output interval's."""
        return self.piping()

    def piping(self):
        """The seepage at the bed surface: ``exit_gradient``, the largest upward hydraulic
        gradient leaving the bed (:attr:`SandBed.last_exit_gradient`, averaged over
        sand.piping_time; 0 before the first bed update and where the seepage is downward), and
        ``piping_safety_factor`` i_c / i_exit (:func:`isph_twin.core.loads.piping_safety_factor`:
        capped at loads.FS_CAP)."""
        i_exit = float(self.bed.last_exit_gradient)
        return {'exit_gradient': i_exit,
                'piping_safety_factor': loads.piping_safety_factor(self.bed.i_crit, i_exit)}

    def geometry(self):
        return [line for _, line in self.geometry_lines]


# ------------------------------------------------------------------------------ vertical jet
class VerticalJet(ScourCase):
    """Plane jet of width B and speed u0 from a submerged nozzle h = (h/B) B above a sand bed
    in a tank whose side walls are overflow weirs (outflow keeps the level steady).

    The nozzle is a pipe of width B with solid walls, closed at the top; the inflow is a
    velocity-inlet buffer under the cap (:class:`boundaries.Inlet`), so the pipe is a pump
    that feeds u B per unit width into the pool. Water spilling over the tank walls leaves.
    """

    name = 'vertical_jet'
    forcing_kind = 'inflow'

    def __init__(self, cfg):
        dx = cfg['solver.dx']
        rho0 = cfg['solver.rho0']
        layers = geo.wall_layers(dx, cfg['solver.h_factor'] * dx)
        nb_ = geo.cells(cfg['vertical_jet.nozzle_width'], dx, 'vertical_jet.nozzle_width')
        B = nb_ * dx
        nw = int(round(cfg['vertical_jet.tank_width'] / dx))
        if (nw - nb_) % 2:
            nw += 1                   # nozzle edges on lattice lines: same parity as B/dx
        W = nw * dx
        Ds = max(1, int(round(cfg['vertical_jet.bed_depth'] / dx))) * dx
        Hw = max(1, int(round(cfg['vertical_jet.water_depth'] / dx))) * dx
        h = max(1, int(round(cfg['vertical_jet.height_ratio'] * B / dx))) * dx
        T = 2 * layers * dx                      # nozzle wall thickness (support on each face)
        pipe = max(B, 6 * dx)
        z_cap = h + pipe
        if z_cap + T > Hw - 2 * dx:
            raise ValueError(f'the nozzle (exit {h:.3g} m, top {z_cap + T:.3g} m above the bed) '
                             f'does not fit under the water surface at {Hw:.3g} m: raise '
                             'vertical_jet.water_depth')
        if W < B + 2 * T + 4 * dx:
            raise ValueError('vertical_jet.tank_width is too small for the nozzle')
        self.B, self.W, self.h, self.z_cap = B, W, h, z_cap
        x_l, x_r = -W / 2, W / 2
        t_wall = layers * dx
        # walls: tank (side walls = weirs at the water depth), nozzle walls and cap
        # the side walls have a top and an outer face, because water runs over them (weirs)
        tank, tank_n = geo.tank(x_l, x_r, -Ds, Hw, dx, layers, overflow=True)
        lw, lw_n = geo.solid_box(-B / 2 - T, -B / 2, h, z_cap, dx, faces='lrb')
        rw, rw_n = geo.solid_box(B / 2, B / 2 + T, h, z_cap, dx, faces='lrb')
        cap, cap_n = geo.solid_box(-B / 2 - T, B / 2 + T, z_cap, z_cap + T, dx, faces='lrbt')
        solids = [(-B / 2 - T, B / 2 + T, h, z_cap + T)]
        pool = geo.block(x_l, x_r, 0.0, Hw, dx)
        pool = pool[_outside(pool, solids, 0.25 * dx)]
        self.inlet = boundaries.Inlet(-B / 2, B / 2, z_cap - 3 * dx, -1.0, dx, depth_rows=3)
        self.inlet.set_velocity(0.0)
        buf = self.inlet.initial_rows()
        in_pipe = geo.block(-B / 2, B / 2, h, z_cap - 3 * dx, dx)
        sand = geo.block(x_l, x_r, -Ds, 0.0, dx)
        st = _state([(pool, sph.FLUID, None), (in_pipe, sph.FLUID, None),
                     (buf, sph.FLUID, None), (sand, sph.SAND, None),
                     (tank, sph.WALL, tank_n), (lw, sph.WALL, lw_n), (rw, sph.WALL, rw_n),
                     (cap, sph.WALL, cap_n)], dx, rho0)
        bounds = (x_l - t_wall - 0.5, x_r + t_wall + 0.5, -Ds - t_wall - 0.1,
                  z_cap + T + Hw + 1.0)
        mcfg = model_config(cfg)
        model = ISPH(st, mcfg, bounds=bounds)
        # the supply pipe is closed: the gap its feed rows leave under the cap is not a free
        # surface (which would make the pipe a 0-pressure pocket and slow the jet)
        model.no_surface.append((-B / 2, B / 2, h, z_cap))
        bed = SandBed(model, mcfg, x_l, -Ds, nw, int(round((Ds + Hw) / dx)))
        outlet = (x_l - 2 * t_wall, x_r + 2 * t_wall, -Ds - t_wall, bounds[3] - 0.5)
        geometry = [
            ('tank', np.array([[x_l, Hw], [x_l, -Ds], [x_r, -Ds], [x_r, Hw]])),
            ('nozzle_left', np.array([[-B / 2 - T, z_cap + T], [-B / 2 - T, h], [-B / 2, h],
                                      [-B / 2, z_cap], [B / 2, z_cap], [B / 2, h],
                                      [B / 2 + T, h], [B / 2 + T, z_cap + T],
                                      [-B / 2 - T, z_cap + T]])),
        ]
        info = {'B': B, 'u0': cfg['vertical_jet.velocity'], 'h': h, 'h_over_B': h / B,
                'tank_width': W, 'bed_depth': Ds, 'water_depth': Hw, 'dx': dx,
                'u_bc_flat': bed.u_bc_flat, 'fall_velocity': bed.ws,
                'sand_particles': int(np.count_nonzero(st.kind == sph.SAND))}
        super().__init__(cfg, model, bed, outlet, geometry, info)
        self._wall_band = (x_l + 2 * dx, x_l + 12 * dx)
        self.speed = float(cfg['vertical_jet.velocity'])
        self.ramp = float(cfg['vertical_jet.ramp_time'])

    def pool_level(self):
        """Water level of the pool [m]: top water particle near the left wall + dx/2."""
        st = self.model.state
        x0, x1 = self._wall_band
        m = (st.kind == sph.FLUID) & (st.pos[:, 0] > x0) & (st.pos[:, 0] < x1)
        if not m.any():
            return 0.0
        return float(st.pos[m, 1].max()) + 0.5 * self.model.dx

    def pool_pressure_excess(self, x, z, half=0.03):
        """Mean pressure of the water within ``half`` [m] of (x, z), less the hydrostatic one
        below :meth:`pool_level` [Pa] (nan where no water is there): how far the pool's
        pressure strays from rest, away from the jet."""
        st = self.model.state
        box = ((st.kind == sph.FLUID) & (np.abs(st.pos[:, 0] - x) < half)
               & (np.abs(st.pos[:, 1] - z) < half))
        if not box.any():
            return math.nan
        rho_g = self.model.rho0 * abs(self.model.gz)
        return float(np.mean(st.p[box] - rho_g * (self.pool_level() - st.pos[box, 1])))

    def set_speed(self, u):
        """Jet exit speed [m/s] (>= 0) from now on."""
        if not (isinstance(u, (int, float)) and math.isfinite(u)) or u < 0.0 or u > 20.0:
            raise ValueError(f'jet speed must be finite, in [0, 20] m/s; got {u!r}')
        self.speed = float(u)

    def check_input(self, kind, values):
        """The vertical nozzle takes the downward component of an inflow (vz <= 0, at most
        20 m/s; a horizontal component cannot be applied and is an error)."""
        super().check_input(kind, values)
        if kind == 'inflow':
            vx, vy, vz = values
            if vz > 0.0:
                raise ValueError(f'inflow points up (linear.z = {vz} m/s); the vertical jet '
                                 'feeds downward (linear.z <= 0)')
            if math.hypot(vx, vy) > 1e-6 * max(1.0, abs(vz)):
                raise ValueError(f'inflow has a horizontal component ({vx}, {vy}) m/s; the '
                                 'nozzle is vertical')
            if -vz > 20.0:
                raise ValueError(f'jet speed must be finite, in [0, 20] m/s; got {-vz!r}')

    def set_inflow(self, vx, vy, vz):
        """An inflow velocity vector (checked by :meth:`check_input`)."""
        self.check_input('inflow', (vx, vy, vz))
        self.set_speed(-vz)

    def drive_value(self):
        return self.speed

    def current_flux(self):
        return self.inlet.flux

    def demand(self):
        return self.speed * self.B

    def _apply_forcing(self):
        ramp = 1.0 if self.ramp <= 0.0 else min(1.0, self.t / self.ramp)
        self.inlet.set_velocity(self.speed * ramp)

    def _after_step(self, dt):
        self.inlet.apply(self.model, dt)


# -------------------------------------------------------------------------- seawall overflow
def honma_discharge(level, crest, c=0.35, g=9.81):
    """Complete-overflow discharge per unit width [m^2/s] of Honma's weir formula,
    q = c h1 sqrt(2 g h1), h1 = level - crest (0 when the level is below the crest); and the
    critical depth on the crest, (q^2/g)^(1/3) (0.63 h1 for c = 0.35)."""
    h1 = level - crest
    if not h1 > 0.0:
        return 0.0, 0.0
    q = c * h1 * math.sqrt(2.0 * g * h1)
    return q, (q * q / g) ** (1.0 / 3.0)


class SeawallOverflow(ScourCase):
    """An impermeable seawall (crest z_c above the landward ground, width w_c) with a sand
    ground behind it and, optionally, a porous rubble mound at the landward toe.

    The sea is not modelled: its water level eta(t) gives the overflow discharge by Honma's
    complete-overflow formula (the land side drains freely), which enters through a horizontal
    velocity inlet on the crest (:class:`boundaries.CrestInlet`) at the critical depth. The
    nappe falls onto the ground and runs off the landward end (outlet). With
    ``seawall.forcing = inflow`` an inflow velocity through ``seawall.inflow_depth`` drives it
    instead.
    """

    name = 'seawall_overflow'
    allows_dry = True

    def __init__(self, cfg):
        dx = cfg['solver.dx']
        rho0 = cfg['solver.rho0']
        self.g = cfg['solver.gravity']
        layers = geo.wall_layers(dx, cfg['solver.h_factor'] * dx)
        t_wall = layers * dx
        zc = geo.cells(cfg['seawall.crest_height'], dx, 'seawall.crest_height') * dx
        wc = max(geo.cells(cfg['seawall.crest_width'], dx, 'seawall.crest_width'),
                 2 * layers) * dx
        if wc < 4 * dx:
            raise ValueError('seawall.crest_width must be at least 4 spacings')
        nl = geo.cells(cfg['seawall.land_length'], dx, 'seawall.land_length')
        L = nl * dx
        Ds = max(1, int(round(cfg['seawall.bed_depth'] / dx))) * dx
        self.zc, self.wc, self.L = zc, wc, L
        self.forcing_kind = cfg['seawall.forcing']
        self.c = cfg['seawall.weir_coefficient']
        self.level = float(cfg['seawall.water_level'])
        self.inflow_u = 0.0
        self.inflow_depth = float(cfg['seawall.inflow_depth'])
        self.ramp = float(cfg['seawall.ramp_time'])
        wall, wall_n = geo.solid_box(-wc, 0.0, -Ds, zc, dx, faces='lrt')
        # water leaves over the land end's wall (the outlet): it has a top and an outer face
        bottom, bottom_n = geo.tank(-wc, L, -Ds, 0.0, dx, layers, left=False, overflow=True)
        sand = geo.block(0.0, L, -Ds, 0.0, dx)
        parts = [(sand, sph.SAND, None), (wall, sph.WALL, wall_n),
                 (bottom, sph.WALL, bottom_n)]
        zones = None
        lm, hm = cfg['seawall.mound_length'], cfg['seawall.mound_height']
        if lm > 0.0 and hm > 0.0:
            lm = max(1, int(round(lm / dx))) * dx
            hm = max(1, int(round(hm / dx))) * dx
            parts.append((geo.block(0.0, lm, 0.0, hm, dx), sph.ROCK, None))
            zones = np.array([[0.0, lm, 0.0, hm, cfg['seawall.mound_porosity'],
                               cfg['seawall.mound_stone']]])
        st = _state(parts, dx, rho0)
        self.inlet = boundaries.CrestInlet(-wc, zc, dx, columns=3)
        top = zc + 2.0 + 10 * dx
        m = max(1.0, 20 * dx)        # room beyond the outlet (the domain bounds are a check)
        bounds = (-wc - t_wall - m, L + t_wall + m, -Ds - t_wall - 0.1, top + m)
        mcfg = model_config(cfg)
        model = ISPH(st, mcfg, zones=zones, bounds=bounds)
        bed = SandBed(model, mcfg, 0.0, -Ds, nl, int(round((Ds + zc) / dx)) + 4)
        outlet = (-wc - 2 * dx, L + 2 * t_wall, -Ds - t_wall, top)
        geometry = [('seawall', np.array([[-wc, -Ds], [-wc, zc], [0.0, zc], [0.0, -Ds]])),
                    ('ground', np.array([[0.0, -Ds], [L, -Ds], [L, 0.0]]))]
        if zones is not None:
            geometry.append(('mound', np.array([[0.0, 0.0], [0.0, hm], [lm, hm], [lm, 0.0]])))
        # the wall above the landward ground: its landward face and crest from the particles,
        # its sea face hydrostatic below the input level (the sea is not modelled); the
        # moment about the landward toe (0, 0). The wall stands on the model's impermeable
        # bottom: no uplift on its base.
        self.faces = [loads.Face('sea_face', (-wc, 0.0), (-wc, zc), (-1.0, 0.0), 'hydrostatic'),
                      loads.Face('crest', (-wc, zc), (0.0, zc), (0.0, 1.0)),
                      loads.Face('land_face', (0.0, 0.0), (0.0, zc), (1.0, 0.0))]
        self.toe = (0.0, 0.0)
        info = {'crest_height': zc, 'crest_width': wc, 'land_length': L, 'bed_depth': Ds,
                'dx': dx, 'u_bc_flat': bed.u_bc_flat, 'fall_velocity': bed.ws,
                'forcing': self.forcing_kind,
                'sand_particles': int(np.count_nonzero(st.kind == sph.SAND)),
                'i_crit': bed.i_crit,
                'load': ('seawall above the landward ground (z >= 0), per metre of wall, x '
                         'landward, moment about the landward toe (0, 0), landward '
                         'overturning positive; land face and crest from the particle '
                         'pressure, sea face hydrostatic below the input water level (the '
                         'sea is not modelled; its ground taken at z = 0); no base uplift '
                         '(the wall stands on the impermeable bottom of the model)')}
        super().__init__(cfg, model, bed, outlet, geometry, info)

    def check_input(self, kind, values):
        """A water level within +-100 m; an inflow over the crest that runs landward
        (0 <= vx <= 50 m/s) through seawall.inflow_depth, without other components."""
        super().check_input(kind, values)
        if kind == 'inflow':
            vx, vy, vz = values
            if vx < 0.0 or vx > 50.0:
                raise ValueError(f'crest inflow must run landward, 0 <= linear.x <= 50 m/s; '
                                 f'got {vx}')
            if math.hypot(vy, vz) > 1e-6 * max(1.0, vx):
                raise ValueError(f'crest inflow has a vertical or lateral component ({vy}, '
                                 f'{vz})')

    def set_water_level(self, z):
        """Sea-side water level [m above the landward ground]."""
        self.check_input('water_level', (z,))
        self.level = float(z)

    def set_inflow(self, vx, vy, vz):
        """Inflow velocity over the crest (checked by :meth:`check_input`)."""
        self.check_input('inflow', (vx, vy, vz))
        self.inflow_u = float(vx)

    def drive_value(self):
        return self.level if self.forcing_kind == 'water_level' else self.inflow_u

    def current_flux(self):
        return self.inlet.q

    def discharge(self):
        """(q [m^2/s], depth on the crest [m]) the current input asks for."""
        if self.forcing_kind == 'water_level':
            return honma_discharge(self.level, self.zc, self.c, self.g)
        return self.inflow_u * self.inflow_depth, self.inflow_depth

    def demand(self):
        return self.discharge()[0]

    def _apply_forcing(self):
        q, depth = self.discharge()
        ramp = 1.0 if self.ramp <= 0.0 else min(1.0, self.t / self.ramp)
        self.inlet.set_flow(q * ramp, depth)

    def _after_step(self, dt):
        self.inlet.apply(self.model, dt)

    def sea_level(self):
        """The sea-side water level that loads the sea face [m]: the input level; with
        ``seawall.forcing = inflow``, the crest plus the critical depth of the inflow's
        discharge (Honma's overflow run backwards, h1 = (q / (c sqrt(2 g)))^(2/3))."""
        if self.forcing_kind == 'water_level':
            return self.level
        q = self.inflow_u * self.inflow_depth
        if q <= 0.0 or self.c <= 0.0:
            return self.zc
        return self.zc + (q / (self.c * math.sqrt(2.0 * self.g))) ** (2.0 / 3.0)

    def wall_load(self):
        """Load on the seawall (see ``info['load']``): ``seawall_fx`` [N/m] (landward +),
        ``seawall_fz`` [N/m] (up +), ``seawall_moment`` [N m/m] about the landward toe
        (landward overturning +), and the horizontal force of each side, ``seawall_fx_sea``
        (hydrostatic, from the level) and ``seawall_fx_land`` (particles)."""
        (fx, fz), m, parts = loads.structure_load(self.model, self.faces, self.toe,
                                                  level=self.sea_level())
        return {'seawall_fx': fx, 'seawall_fz': fz, 'seawall_moment': m,
                'seawall_fx_sea': parts['sea_face'][0], 'seawall_fx_land': parts['land_face'][0]}

    def loads(self):
        return {**super().loads(), **self.wall_load()}


# ------------------------------------------------------------------- pipeline in a current
class PipelineScour(ScourCase):
    """Scour below a pipeline lying on a sand bed in a steady current (Mao 1986; the measured
    S/D(t) is :mod:`isph_twin.cases.validation_data` ``mao1986``).

    A periodic channel of length ``pipeline.length`` under a rigid lid ``pipeline.water_depth``
    above the initial bed (z = 0); a sand bed from ``-sand_upstream`` to ``sand_downstream``
    around the pipe, closed by a fixed (wall) bed across the periodic seam; a rigid pipe of
    diameter D resting on the bed at x = 0. A body force along x (:class:`CurrentDrive`, the
    channel's driving pressure gradient) holds the mean current at ``pipeline.velocity``,
    ramped from rest. Sand carried downstream comes back in upstream, as in a recirculating
    flume. The pressure difference across the pipe drives seepage under it through the porous
    bed; the scour starts there and in the lee.
    """

    name = 'pipeline_scour'
    forcing_kind = 'inflow'
    # the times of Mao's measured bed profiles: profile_<t>s.csv is written at each
    profile_times = (11.0, 18.0, 25.0)
    # S, the scour depth below the pipe, is the deepest point within this window around it, in
    # diameters (Mao's holes reach about 3 D downstream; the ends of the sand bed, where it
    # meets the fixed bed, scour on their own and are not S)
    s_window = (-2.0, 4.0)

    def __init__(self, cfg):
        dx = cfg['solver.dx']
        rho0 = cfg['solver.rho0']
        layers = geo.wall_layers(dx, cfg['solver.h_factor'] * dx)
        t_wall = layers * dx
        D = float(cfg['pipeline.diameter'])
        R = 0.5 * D
        Hw = geo.cells(cfg['pipeline.water_depth'], dx, 'pipeline.water_depth') * dx
        L = geo.cells(cfg['pipeline.length'], dx, 'pipeline.length') * dx
        lu = geo.cells(cfg['pipeline.sand_upstream'], dx, 'pipeline.sand_upstream') * dx
        ld = geo.cells(cfg['pipeline.sand_downstream'], dx, 'pipeline.sand_downstream') * dx
        Ds = max(1, int(round(cfg['pipeline.bed_depth'] / dx))) * dx
        fixed = L - lu - ld
        if fixed < 2 * t_wall - 1e-9 * dx:
            raise ValueError(f'pipeline.length = {L:.4g} m leaves {fixed:.4g} m of fixed bed '
                             f'beside the sand ({lu:.4g} + {ld:.4g} m); it needs at least '
                             f'{2 * t_wall:.4g} m (two kernel supports)')
        if D < 4 * dx:
            raise ValueError(f'pipeline.diameter = {D} m is under 4 spacings dx = {dx} m')
        if Hw < D + 4 * dx:
            raise ValueError('pipeline.water_depth leaves less than 4 spacings above the pipe')
        self.D, self.Hw, self.L = D, Hw, L
        x_s0, x_s1 = -lu, ld
        x0 = x_s0 - 0.5 * fixed                 # the periodic channel is [x0, x0 + L)
        zc = R                                   # the pipe rests on the bed
        pipe, pipe_n = geo.disc(0.0, zc, R, dx)
        water = geo.block(x0, x0 + L, 0.0, Hw, dx)
        water = water[np.hypot(water[:, 0], water[:, 1] - zc) >= R + 0.25 * dx]
        sand = geo.block(x_s0, x_s1, -Ds, 0.0, dx)
        lid, lid_n = geo.slab(x0, x0 + L, Hw, Hw + t_wall, dx, (0.0, 1.0))
        base, base_n = geo.slab(x0, x0 + L, -Ds - t_wall, -Ds, dx, (0.0, -1.0))
        parts = [(water, sph.FLUID, None), (sand, sph.SAND, None), (pipe, sph.WALL, pipe_n),
                 (lid, sph.WALL, lid_n), (base, sph.WALL, base_n)]
        # the fixed bed across the seam: its top and the face against the sand
        for a, b, faces in ((x0, x_s0, 'tr'), (x_s1, x0 + L, 'tl')):
            if b - a > 0.5 * dx:
                fp, fn = geo.solid_box(a, b, -Ds, 0.0, dx, faces=faces)
                parts.append((fp, sph.WALL, fn))
        st = _state(parts, dx, rho0)
        bounds = (x0 - 1.0, x0 + L + 1.0, -Ds - t_wall - 0.1, Hw + t_wall + 0.1)
        mcfg = model_config(cfg)
        model = ISPH(st, mcfg, period_x=L, x0=x0, bounds=bounds)
        # the channel is closed (bed, pipe, lid): no particle in it is a free surface, not even
        # where the wake or the gap thins the particles out (a P = 0 point there pulled water
        # against the lid and through it)
        model.no_surface.append((x0 - 1.0, x0 + L + 1.0, -Ds - t_wall, Hw + t_wall))
        nrow = int(round(Ds / dx)) + int(round(0.5 * Hw / dx))
        bed = SandBed(model, mcfg, x_s0, -Ds, int(round((x_s1 - x_s0) / dx)), nrow)
        bed.block_sites(lambda p: np.hypot(p[:, 0], p[:, 1] - zc) < R + 0.45 * dx)
        outlet = (x0 - 2.0, x0 + L + 2.0, -Ds - 2 * t_wall, Hw + 2 * t_wall)
        circle = np.linspace(0.0, 2.0 * math.pi, 73)
        geometry = [('pipe', np.column_stack([R * np.cos(circle), zc + R * np.sin(circle)])),
                    ('channel', np.array([[x0, Hw], [x0 + L, Hw]])),
                    ('bed', np.array([[x0, 0.0], [x_s0, 0.0], [x_s0, -Ds], [x_s1, -Ds],
                                      [x_s1, 0.0], [x0 + L, 0.0]]))]
        nu = cfg['solver.nu']
        self.speed = float(cfg['pipeline.velocity'])
        self.ramp = float(cfg['pipeline.ramp_time'])
        self.inlet = boundaries.CurrentDrive(cfg['pipeline.drive_time'])
        # the developed flume flow that reaches the pipe, held over the fixed bed across the
        # seam (None: the channel's own wake comes round)
        self.approach = None
        if cfg['pipeline.approach'] == 'log_law':
            self.approach = boundaries.ApproachProfile(
                x_s1, x_s0, Hw, bed.z_rough, float(cfg['pipeline.approach_time']), L)
        self.zc, self.x0c = zc, x0
        self.onset = cfg['pipeline.onset']
        # a length, so that every resolution starts from the same tunnel, but never under the
        # ONSET_MIN_ROWS rows the model needs to carry a gap flow
        self.onset_depth = max(float(cfg['pipeline.onset_depth']), ONSET_MIN_ROWS * dx)
        self.onset_time = None               # when the onset opened the tunnel (None: not yet)
        self.onset_grains = 0
        self._onset_sand = (float(cfg['sand.porosity']), float(cfg['sand.grain_density']),
                            float(rho0), float(cfg['solver.gravity']))
        info = {'D': D, 'U': self.speed, 'water_depth': Hw, 'length': L, 'bed_depth': Ds,
                'sand_from': x_s0, 'sand_to': x_s1, 'dx': dx, 'D_over_dx': D / dx,
                'onset_depth': self.onset_depth,
                'reynolds': self.speed * D / nu, 'u_bc_flat': bed.u_bc_flat,
                'fall_velocity': bed.ws,
                'sand_particles': int(np.count_nonzero(st.kind == sph.SAND))}
        super().__init__(cfg, model, bed, outlet, geometry, info)

    def check_input(self, kind, values):
        """The current: an inflow along +x (0 <= linear.x <= 10 m/s) without other
        components; a water level cannot drive this case."""
        super().check_input(kind, values)
        if kind == 'water_level':
            raise ValueError('the pipeline case is driven by a current (inflow), not a level')
        vx, vy, vz = values
        if vx < 0.0 or vx > 10.0:
            raise ValueError(f'current must run along +x, 0 <= linear.x <= 10 m/s; got {vx}')
        if math.hypot(vy, vz) > 1e-6 * max(1.0, vx):
            raise ValueError(f'current has a vertical or lateral component ({vy}, {vz})')

    def set_inflow(self, vx, vy, vz):
        """Mean velocity of the undisturbed current (checked by :meth:`check_input`)."""
        self.check_input('inflow', (vx, vy, vz))
        self.speed = float(vx)

    def drive_value(self):
        return self.speed

    def current_flux(self):
        return boundaries.CurrentDrive.mean_velocity(self.model) * self.Hw

    def demand(self):
        return self.speed * self.Hw

    def _apply_forcing(self):
        ramp = 1.0 if self.ramp <= 0.0 else min(1.0, self.t / self.ramp)
        self.inlet.set_target(self.speed * ramp)
        self.inlet.apply(self.model)
        # before the step, whose neighbour list then sees the opened tunnel
        if self.onset == 'sumer2001' and self.onset_time is None:
            if boundaries.CurrentDrive.mean_velocity(self.model) >= self.onset_velocity():
                self.onset_grains = self._open_tunnel()
                self.onset_time = self.t

    def _after_step(self, dt):
        if self.approach is not None:
            self.approach.apply(self.model, dt)
        self.inlet.advance(self.model, dt)

    def embedment(self):
        """e [m]: how deep the pipe's underside lies in the bed (the highest bed surface
        within half a spacing of the pipe's axis above the underside; below 0: a gap)."""
        x, zb, _ = self.bed.profile()
        under = np.abs(x) <= 0.5 * self.bed.dx + 1e-12
        return float(zb[under].max()) - (self.zc - 0.5 * self.D)

    def onset_velocity(self):
        """Sumer et al. (2001)'s critical current for scour to break out below the pipe at
        its present embedment (:func:`isph_twin.core.scour.pipeline_onset_velocity`)."""
        return pipeline_onset_velocity(self.D, self.embedment(), *self._onset_sand)

    def _open_tunnel(self):
        """The onset (``pipeline.onset``): the grains within :attr:`onset_depth`
        (``pipeline.onset_depth``, at least :data:`ONSET_MIN_ROWS` spacings) of the pipe's
        underside pipe away, as the breakthrough of seepage and sand
        under a pipe does. Each becomes suspended and trades places with the water particle
        nearest to the point 3 D downstream of it at mid-depth (the piped sand carried off),
        taking that particle's velocity; the water takes the grain's place at rest. Sand is
        conserved. Returns the grains moved."""
        bed, st = self.bed, self.model.state
        occ, site = bed._grid()
        ix, iz = np.nonzero(occ & (site >= 0))
        c = bed.centre(ix, iz)
        reach = 0.5 * self.D + self.onset_depth
        under = np.hypot(c[:, 0], c[:, 1] - self.zc) < reach
        water = np.flatnonzero(st.kind == sph.FLUID)
        moved = 0
        for i in site[ix[under], iz[under]]:
            tx = self.x0c + (st.pos[i, 0] + 3.0 * self.D - self.x0c) % self.L
            d2 = (st.pos[water, 0] - tx) ** 2 + (st.pos[water, 1] - 0.5 * self.Hw) ** 2
            k = int(np.argmin(d2))
            j = water[k]
            water = np.delete(water, k)
            st.pos[[i, j]] = st.pos[[j, i]]
            st.vel[i] = st.vel[j]
            st.vel[j] = 0.0
            st.kind[i] = sph.SUSPENDED
            st.eps[i] = 1.0
            moved += 1
        return moved

    def scour_below_pipe(self):
        """(S, x of the deepest point) [m]: the deepest scour within :attr:`s_window`."""
        x, zb, zb0 = self.bed.profile()
        m = (x >= self.s_window[0] * self.D) & (x <= self.s_window[1] * self.D)
        depth = (zb0 - zb)[m]
        k = int(np.argmax(depth))
        return float(depth[k]), float(x[m][k])

    def observe(self, model=None):
        out = super().observe(model)
        s, xs = self.scour_below_pipe()
        out['S_over_D'] = s / self.D
        out['x_at_S'] = xs
        out['mean_velocity'] = boundaries.CurrentDrive.mean_velocity(self.model)
        out['body_force'] = self.inlet.force
        out['onset_velocity'] = self.onset_velocity()
        out['scour_onset'] = 0.0 if self.onset_time is None else 1.0
        return out


def vertical_jet(cfg):
    return VerticalJet(cfg)


def seawall_overflow(cfg):
    return SeawallOverflow(cfg)


def pipeline_scour(cfg):
    return PipelineScour(cfg)
