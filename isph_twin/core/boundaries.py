"""Open boundaries: an inlet that feeds water at a prescribed velocity, an outlet that takes it
out. Numpy and numba on the solver's state; the cases drive them between steps.

Inlet (velocity inlet with a buffer, as in SPH open-boundary practice, e.g. Lastiwka, Basa &
Quinlan 2009, Int. J. Numer. Methods Fluids 61, 709, in a simplified form): a rectangular buffer
[x0, x1] x [z0, z1] whose mobile particles have their velocity set to the inlet velocity u_in
after every step, so they advance as a rigid block; whenever the newest row has moved a full
spacing dx into the buffer, a new row is added at the upstream edge. The flux into the domain is
then exactly u_in . n times the inlet width (per unit depth), in rows of dx.

Outlet: mobile particles that cross a line (or leave a box) are removed.
"""

import math

import numba as nb
import numpy as np

from . import sph
from .statedict import array_vars
from .statedict import load_vars
from .statedict import scalar_vars


class Inlet:
    """Velocity inlet of width ``x1 - x0`` feeding along ``direction`` (+1: +z, -1: -z) from the
    edge ``z_edge`` of a buffer ``depth`` deep (the buffer lies on the upstream side)."""

    def __init__(self, x0, x1, z_edge, velocity, dx, depth_rows=3):
        if velocity == 0.0:
            raise ValueError('inlet velocity must not be zero')
        self.x0, self.x1 = float(x0), float(x1)
        self.dx = float(dx)
        self.w = float(velocity)                 # signed vertical velocity of the feed
        self.sign = 1.0 if velocity > 0 else -1.0
        self.z_edge = float(z_edge)              # where water enters the domain
        self.depth = depth_rows * self.dx
        # the buffer spans the depth upstream of the edge
        self.z_far = self.z_edge - self.sign * self.depth
        ncol = int(round((self.x1 - self.x0) / self.dx))
        self.xs = self.x0 + (np.arange(ncol) + 0.5) * self.dx
        self._row_z = None                        # z of the newest row
        self.injected = 0

    def state_dict(self):
        """What evolves in the inlet (state protocol, :mod:`isph_twin.core.statedict`)."""
        return {'class': type(self).__name__, 'scalars': scalar_vars(self),
                'arrays': array_vars(self)}

    def load_state_dict(self, d):
        load_vars(self, d['scalars'], d['arrays'])

    def set_velocity(self, speed):
        """Feed speed [m/s] (>= 0) along the inlet's direction; 0 holds the buffer still."""
        if not math.isfinite(speed) or speed < 0.0:
            raise ValueError(f'inlet speed must be finite and >= 0, got {speed}')
        self.w = self.sign * float(speed)

    def initial_rows(self):
        """Positions that fill the buffer at t = 0 (depth_rows rows)."""
        rows = int(round(self.depth / self.dx))
        zs = self.z_far + self.sign * (np.arange(rows) + 0.5) * self.dx
        self._row_z = float(zs[0])
        gx, gz = np.meshgrid(self.xs, zs, indexing='ij')
        return np.column_stack([gx.ravel(), gz.ravel()])

    def in_buffer(self, pos):
        lo, hi = sorted((self.z_far, self.z_edge))
        return (pos[:, 0] >= self.x0) & (pos[:, 0] <= self.x1) & (pos[:, 1] >= lo) & \
            (pos[:, 1] < hi)

    def apply(self, model, dt):
        """After a step: move the feed rows (kind INLET, which the solver does not advect) by
        w dt, release those that crossed the edge as water, advance the newest row and add rows
        at the upstream edge as they are due. Returns the number of particles added."""
        st = model.state
        lo, hi = sorted((self.z_far, self.z_edge))
        _kinematic(st, (self.x0, self.x1, True, lo, hi), 0.0, self.w, dt)
        if self._row_z is None:
            self._row_z = self.z_far + 0.5 * self.sign * self.dx
        self._row_z += self.w * dt
        added = 0
        while self.sign * (self._row_z - self.z_far) >= 1.5 * self.dx - 1e-12:
            self._row_z -= self.sign * self.dx
            pos = np.column_stack([self.xs, np.full(self.xs.size, self._row_z)])
            model.add_particles(pos, (0.0, self.w), kind=sph.INLET)
            added += self.xs.size
        self.injected += added
        return added

    @property
    def flux(self):
        """Volume flux per unit depth [m^2/s] the inlet feeds."""
        return abs(self.w) * (self.x1 - self.x0)


def remove_outside(model, x0, x1, z0, z1):
    """Outlet: remove moving particles (water, suspended sand) outside the box; returns how
    many were removed (:func:`remove_outside_counted` splits the count)."""
    return sum(remove_outside_counted(model, x0, x1, z0, z1))


class CrestInlet:
    """Horizontal velocity inlet on a weir crest: a buffer [x_far, x_edge] x [z0, z0 + n dx]
    whose particles move at (u, 0), u > 0 towards +x, with a new column of n particles added
    at x_far each time the newest column has moved one spacing. :meth:`set_flow` chooses the
    depth n dx and u from a discharge per unit width q [m^2/s] and a depth h [m]
    (n = max(1, round(h/dx)), u = q/(n dx), so the flux is q exactly); q = 0 stops the feed.
    """

    def __init__(self, x_far, z0, dx, columns=3, max_rows=1000):
        self.dx = float(dx)
        self.x_far = float(x_far)
        self.x_edge = self.x_far + columns * self.dx
        self.z0 = float(z0)
        self.max_rows = int(max_rows)
        self.rows = 0
        self.u = 0.0
        self.q = 0.0
        self._col_x = self.x_far + 0.5 * self.dx
        self.injected = 0

    def state_dict(self):
        """What evolves in the inlet (state protocol, :mod:`isph_twin.core.statedict`)."""
        return {'class': type(self).__name__, 'scalars': scalar_vars(self),
                'arrays': array_vars(self)}

    def load_state_dict(self, d):
        load_vars(self, d['scalars'], d['arrays'])

    def set_flow(self, q, depth):
        """Discharge per unit width q [m^2/s] through a depth ``depth`` [m]."""
        if not (math.isfinite(q) and math.isfinite(depth)) or q < 0.0 or depth < 0.0:
            raise ValueError(f'crest inlet: need finite q >= 0 and depth >= 0, got {q}, {depth}')
        if q == 0.0 or depth == 0.0:
            self.rows, self.u, self.q = 0, 0.0, 0.0
            return
        self.rows = min(self.max_rows, max(1, int(round(depth / self.dx))))
        self.u = q / (self.rows * self.dx)
        self.q = q

    def in_buffer(self, pos, rows=None):
        rows = self.rows if rows is None else rows
        return (pos[:, 0] >= self.x_far) & (pos[:, 0] < self.x_edge) & \
            (pos[:, 1] >= self.z0) & (pos[:, 1] < self.z0 + rows * self.dx)

    def initial_rows(self):
        """Positions filling the buffer at the current depth."""
        xs = self.x_far + (np.arange(int(round((self.x_edge - self.x_far) / self.dx))) + 0.5) \
            * self.dx
        zs = self.z0 + (np.arange(self.rows) + 0.5) * self.dx
        gx, gz = np.meshgrid(xs, zs, indexing='ij')
        self._col_x = self.x_far + 0.5 * self.dx
        return np.column_stack([gx.ravel(), gz.ravel()])

    def apply(self, model, dt):
        """After a step: impose u in the buffer, add columns as due. Returns particles added."""
        if self.rows == 0:
            return 0
        st = model.state
        _kinematic(st, (self.x_far, self.x_edge, False, self.z0, self.z0 + self.rows * self.dx),
                   self.u, 0.0, dt)
        self._col_x += self.u * dt
        added = 0
        zs = self.z0 + (np.arange(self.rows) + 0.5) * self.dx
        while self._col_x - self.x_far >= 1.5 * self.dx - 1e-12:
            self._col_x -= self.dx
            # the new column goes where the buffer has room (no particle within dx/2)
            pos = np.column_stack([np.full(zs.size, self._col_x), zs])
            near = _occupied(st.pos, st.kind, pos, 0.5 * self.dx)
            pos = pos[~near]
            if pos.shape[0]:
                model.add_particles(pos, (self.u, 0.0), kind=sph.INLET)
                st = model.state
                added += pos.shape[0]
        self.injected += added
        return added


def _kinematic(st, box, u, w, dt):
    """Feed rows move rigidly at (u, w): INLET particles are displaced by (u, w) dt (the
    solver does not advect them, so their spacing stays exact); water that sits in the buffer
    ``box`` (:func:`_kinematic_pass`) joins the feed; feed particles that left the buffer are
    released as water with the feed velocity."""
    _kinematic_pass(st.pos, st.vel, st.kind, float(u), float(w), float(dt), *box)


@nb.njit(cache=True)
def _kinematic_pass(pos, vel, kind, u, w, dt, x_lo, x_hi, x_hi_closed, z_lo, z_hi):
    """One pass of :func:`_kinematic` over the particles; the buffer is x_lo <= x < x_hi
    (<= with ``x_hi_closed``), z_lo <= z < z_hi."""
    udt = u * dt
    wdt = w * dt
    for i in range(pos.shape[0]):
        feed = kind[i] == sph.INLET
        if feed:
            pos[i, 0] += udt
            pos[i, 1] += wdt
        x = pos[i, 0]
        z = pos[i, 1]
        inside = (x >= x_lo and (x <= x_hi if x_hi_closed else x < x_hi) and z >= z_lo
                  and z < z_hi)
        if kind[i] == sph.FLUID and inside:
            kind[i] = sph.INLET
        elif kind[i] == sph.INLET and not inside:
            kind[i] = sph.FLUID
        if kind[i] == sph.INLET or (feed and not inside):
            vel[i, 0] = u
            vel[i, 1] = w


def _occupied(pos, kind, targets, r):
    """Which target points have a mobile particle within r."""
    mob = (kind == sph.FLUID) | (kind == sph.SUSPENDED) | (kind == sph.INLET)
    p = pos[mob]
    out = np.zeros(targets.shape[0], bool)
    for k, t in enumerate(targets):
        d2 = np.sum((p - t) ** 2, axis=1)
        out[k] = d2.size > 0 and d2.min() < r * r
    return out


class CurrentDrive:
    """The driving pressure gradient of a periodic channel, as a body force along x that holds
    the mean velocity of the water at a target (a proportional-integral control with response
    time ``tau``): f = (U - u)/tau + I, dI/dt = (U - u)/tau^2, u the mean x-velocity of the
    mobile particles. The periodic counterpart of an inlet: it is what feeds the current
    (Mao's pipeline case)."""

    def __init__(self, tau):
        if not (math.isfinite(tau) and tau > 0.0):
            raise ValueError(f'drive response time must be finite and > 0, got {tau}')
        self.tau = float(tau)
        self.target = 0.0
        self.integral = 0.0                      # [m/s^2]
        self.force = 0.0                         # the body force of the current step

    def state_dict(self):
        """What evolves in the drive (state protocol, :mod:`isph_twin.core.statedict`)."""
        return {'class': type(self).__name__, 'scalars': scalar_vars(self),
                'arrays': array_vars(self)}

    def load_state_dict(self, d):
        load_vars(self, d['scalars'], d['arrays'])

    @staticmethod
    def mean_velocity(model):
        """Mean x-velocity of the water and suspended sand [m/s]."""
        st = model.state
        mob = (st.kind == sph.FLUID) | (st.kind == sph.SUSPENDED)
        return float(st.vel[mob, 0].mean()) if mob.any() else 0.0

    def set_target(self, speed):
        if not math.isfinite(speed):
            raise ValueError(f'drive target must be finite, got {speed}')
        self.target = float(speed)

    def apply(self, model):
        """Set the model's body force along x for the next step."""
        self.force = (self.target - self.mean_velocity(model)) / self.tau + self.integral
        model.gx = self.force

    def advance(self, model, dt):
        """After a step of length dt: integrate the remaining error."""
        self.integral += (self.target - self.mean_velocity(model)) * dt / self.tau ** 2


class ApproachProfile:
    """A relaxation zone that holds the approach flow of a periodic channel at the shape of the
    log law of a rough bed, as the turbulence of a developed flume flow does before it reaches
    an obstacle: without it the channel feeds the obstacle its own wake (Mao's pipeline case).

    Shape f(z) = ln(z/z0) / (ln(H/z0) - 1) for z > z0 (0 below), whose mean over the depth
    [0, H] is 1 exactly (the integral of ln(z/z0) over [0, H] is H (ln(H/z0) - 1)); z0 the
    roughness length, z measured from the bed at z = 0. In the zone [x0, x1) of the periodic
    channel (of length ``period``; the zone may wrap across the seam) each water and
    suspended-sand particle's velocity relaxes towards (k f(z), 0):
        v <- v + c (v_target - v),   c = sin^2(pi s) (1 - exp(-dt / tau)),
    s in [0, 1) its place along the zone (the relaxation is strongest in the middle and
    vanishes at both ends), with k such that the relaxation neither adds nor removes momentum
    along the channel (sum of c (k f - u) = 0): it only redistributes the zone's momentum over
    the depth, as turbulent mixing does, and what drives the current stays the channel's body
    force (:class:`CurrentDrive`). Nothing evolves: the class has no state of its own.
    """

    def __init__(self, x0, x1, depth, z_rough, tau, period):
        if not (math.isfinite(tau) and tau > 0.0):
            raise ValueError(f'approach relaxation time must be finite and > 0, got {tau}')
        if not 0.0 < z_rough < depth:
            raise ValueError(f'roughness length {z_rough} m must lie in (0, depth = {depth} m)')
        self.period = float(period)
        self.x0 = float(x0)
        self.length = (float(x1) - float(x0)) % self.period
        if self.length <= 0.0:
            raise ValueError('approach zone has no length')
        self.depth, self.z_rough, self.tau = float(depth), float(z_rough), float(tau)
        self.norm = math.log(self.depth / self.z_rough) - 1.0

    def shape(self, z):
        """f(z): the log law's velocity over its mean over the depth."""
        z = np.asarray(z, float)
        return np.log(np.maximum(z, self.z_rough) / self.z_rough) / self.norm

    def apply(self, model, dt):
        """Relax the velocities in the zone over a step of length dt towards the log law's
        shape with the zone's own momentum."""
        st = model.state
        s = ((st.pos[:, 0] - self.x0) % self.period) / self.length
        sel = ((s < 1.0) & ((st.kind == sph.FLUID) | (st.kind == sph.SUSPENDED))
               & (st.pos[:, 1] > 0.0))
        if not sel.any():
            return
        c = np.sin(math.pi * s[sel]) ** 2 * (1.0 - math.exp(-dt / self.tau))
        f = self.shape(st.pos[sel, 1])
        u = st.vel[sel, 0]
        cf = float(np.dot(c, f))
        if cf <= 0.0:
            return
        k = float(np.dot(c, u)) / cf
        st.vel[sel, 0] = u + c * (k * f - u)
        st.vel[sel, 1] -= c * st.vel[sel, 1]


def remove_outside_counted(model, x0, x1, z0, z1):
    """Outlet for scour cases: remove water and suspended sand outside the box; returns
    (water removed, sand removed)."""
    st = model.state
    if not _any_outside(st.pos, st.kind, float(x0), float(x1), float(z0), float(z1)):
        return 0, 0                           # the usual case: one pass, no temporaries
    x, z = st.pos[:, 0], st.pos[:, 1]
    mob = (st.kind == sph.FLUID) | (st.kind == sph.SUSPENDED)
    out = mob & ((x < x0) | (x > x1) | (z < z0) | (z > z1))
    n_sand = int(np.count_nonzero(out & (st.kind == sph.SUSPENDED)))
    n = int(np.count_nonzero(out))
    model.remove_particles(out)
    return n - n_sand, n_sand


@nb.njit(cache=True)
def _any_outside(pos, kind, x0, x1, z0, z1):
    """Is any water or suspended-sand particle outside the box [x0, x1] x [z0, z1]?"""
    for i in range(pos.shape[0]):
        k = kind[i]
        if k != sph.FLUID and k != sph.SUSPENDED:
            continue
        x = pos[i, 0]
        z = pos[i, 1]
        if x < x0 or x > x1 or z < z0 or z > z1:
            return True
    return False
