"""SPH operators of the stabilised ISPH step, as fused numba passes over a CSR neighbour list.

Notation: r_ij = r_i - r_j, v_ij = v_i - v_j, W_ij = W(|r_ij|, h) (Wendland C2, see kernel.py),
grad_i W_ij = g(r) r_ij, and F_ij = r_ij . grad_i W_ij / (r_ij^2 + eta^2) (< 0). Particle volumes
are the reference volumes V_j = m_j / rho0 (constant in time; this keeps the PPE matrix exactly
symmetric and avoids inflating volumes where the summation density is truncated at the surface).

Operators (every one a gather over the neighbours j of i):

* density (summation):           rho_i = sum_j m_j W_ij  (self included)
* number density:                n_i = sum_j W_ij  (self included); compared with the lattice value
                                 n0 for free-surface detection (Koshizuka & Oka 1996 in spirit)
* Laplacian (Morris, Fox & Zhu 1997, J. Comput. Phys. 136, 214, eq. 29; Shao & Lo 2003,
  Adv. Water Resour. 26, 787, eq. 12 for the pressure):
                                 <lap f>_i = sum_j 2 V_j F_ij (f_i - f_j)
  and the variable-coefficient form used in the PPE:
                                 <div(k grad P)>_i = sum_j 2 V_j k_ij F_ij (P_i - P_j),
  k_ij = (k_i + k_j)/2, the arithmetic mean: the one for which the hydrostatic pressure is an
  exact discrete solution across a porosity jump, given the difference-form divergence below
  (at rest vhat = k dt g jumps with k, and sum_j 2 V_j k_ij F_ij (P_i - P_j) for linear P
  equals rho0/dt <div vhat>_i only if 2 (k_ij - k_i) = k_j - k_i). A harmonic mean, the usual
  flux-continuity choice of finite volumes, left water on a sand bed with a spurious upward
  acceleration of about g (test_porous_interface.py).
* divergence (Monaghan 1992, Annu. Rev. Astron. Astrophys. 30, 543, eq. 2.9 form):
                                 <div v>_i = -sum_j V_j v_ij . grad_i W_ij
* gradient, difference form with kernel renormalisation (Bonet & Lok 1999, Comput. Methods
  Appl. Mech. Eng. 180, 97; used in ISPH by e.g. Lind et al. 2012, J. Comput. Phys. 231, 1499):
                                 <grad P>_i = L_i^-1 sum_j V_j (P_j - P_i) grad_i W_ij,
                                 L_i = sum_j V_j grad_i W_ij (x) (r_j - r_i)
  which is exact for linear fields, also next to the free surface. L_i is replaced by the identity
  where it is nearly singular (isolated splash particles).

Walls are fixed particles (several layers, each with a unit normal from the water into the wall).
They complete the kernel support in the density and the number density, enter the PPE through the
Neumann condition of the projection (see :func:`assemble_ppe`), are left out of the divergence,
and enter the (renormalised) pressure gradient of free-surface particles only
(:func:`corrector`). In the viscous term a no-slip wall enters with the Morris extrapolated
velocity and a slip wall is left out (no shear).
"""

import math
import sys

import numba as nb
import numpy as np

from .kernel import gradw_factor
from .kernel import w_and_gradw
from .kernel import w_c2
from .serial import serial_namespace

# particle kinds
FLUID = 0
WALL = 1
SAND = 2        # bed sand (fixed until it detaches; scour model)
SUSPENDED = 3   # detached sand carried by the flow
ROCK = 4        # fixed porous material that never erodes (rubble mound)
INLET = 5       # feed rows of an inlet: water moved kinematically by the inlet, not advected

# fewest fluid neighbours of a fluid particle with a PPE equation of its own
MIN_FLUID_NEIGHBOURS = 4

# the wall guard leaves particles alone that are closer than its gap by less than this [dx]
GUARD_SLACK = 0.01

# anti-pairing weight of the shifting gradient, 1 + R (W_ij / W(dx))^4 (Lind et al. 2012)
APR = 0.2

# PPE row status
INACTIVE = 0    # no equation of its own (walls): identity row, no edges
ACTIVE = 1      # unknown pressure
DIRICHLET = 2   # free surface: prescribed pressure (0 or the surface-offset value)


@nb.njit(cache=True, inline='always')
def _sep(xi, zi, pos, j, periodic, px, pz):
    """Separation r_i - r_j (minimum image along each periodic axis: period px along x, pz
    along z, 0 where not periodic)."""
    dx = xi - pos[j, 0]
    dz = zi - pos[j, 1]
    if periodic:
        if px > 0.0:
            dx -= px * np.rint(dx / px)
        if pz > 0.0:
            dz -= pz * np.rint(dz / pz)
    return dx, dz


@nb.njit(cache=True, inline='always')
def _wrap(x, period, origin):
    """A coordinate wrapped into [origin, origin + period) (period 0: unchanged)."""
    if period > 0.0:
        return origin + (x - origin) - period * math.floor((x - origin) / period)
    return x


@nb.njit(cache=True, inline='always')
def _is_mobile(k):
    """Particles that move (water and suspended sand)."""
    return k == FLUID or k == SUSPENDED


@nb.njit(cache=True, inline='always')
def _stored_gradw(gpair, s, r2, h):
    """The gradient factor g(r_ij) of neighbour-list entry s: as :func:`density_pass` stored it
    in ``gpair``, or evaluated from r_ij^2 = ``r2`` (``gpair`` None); bit for bit the same."""
    if gpair is not None:
        return gpair[s]
    return gradw_factor(math.sqrt(r2), h)


@nb.njit(cache=True, inline='always')
def _in_ppe(k):
    """Particles with a pressure unknown and a (Darcy) velocity: everything but walls. Bed
    sand and rock are porous continuum particles of the unified formulation: they take part in
    the PPE, the viscous term and the corrector with their porosity and resistance, but their
    skeleton does not move (:func:`advect` skips them)."""
    return k != WALL


@nb.njit(cache=True, inline='always')
def _face_gap(pos, kind, nrm, i, j, dx, periodic, px, pz):
    """How far particle i is in front of the face of wall particle j (the face dx/2 in front
    of it, along its geometric normal ``nrm[j]``, water -> wall), or inf where j is not a wall
    with a normal that i faces laterally within one spacing: the test :func:`wall_guard` and
    :func:`bed_guard` share."""
    if _in_ppe(kind[j]):
        return math.inf
    nx = nrm[j, 0]
    nz = nrm[j, 1]
    if nx == 0.0 and nz == 0.0:
        return math.inf
    ddx, ddz = _sep(pos[j, 0], pos[j, 1], pos, i, periodic, px, pz)
    dn = nx * ddx + nz * ddz
    tx = ddx - dn * nx
    tz = ddz - dn * nz
    if tx * tx + tz * tz > dx * dx:
        return math.inf
    return dn - 0.5 * dx


@nb.njit(cache=True, parallel=True)
def density_pass(pos, vel, kind, mass, nrm, start, nbr, h, dx0, px, rho0, eta2, noslip,
                 rho, numden, nfluid, lapv, linv, linva, pz=0.0, gradc=None, visc=None,
                 gpair=None):
    """Pass A at positions r^n: density, number density, fluid-neighbour count, Laplacian of
    velocity (fluid rows only, without nu) and the inverse renormalisation matrices (row-major
    2x2) over the fluid neighbours (``linv``) and over all neighbours (``linva``).

    No-slip walls (Morris, Fox & Zhu 1997, section 3.3): a wall particle j behind the face at
    normal distance d_w enters the viscous term with the velocity -(d_w/d_i) v_i, so the velocity
    extrapolates linearly to zero on the face; i.e. v_ij = beta v_i, beta = 1 + d_w/d_i.
    d_i (distance of i from the face) uses the wall normals and a face dx0/2 in front of the first
    wall layer; it is bounded below by dx0/2 and beta by 3 (Morris caps beta at 1.5; that cap left
    the start-up Poiseuille flow 5 % fast at L/dx = 20, while no cap destabilised the dam break).

    With ``gradc`` given, the same pass also accumulates the colour gradient of
    :func:`surface_pressure` into it (the same sums, bit for bit; :func:`surface_values` then
    gives the Dirichlet values without a second pass over the pairs).

    With ``visc`` given (per particle, (nu + nu_t)/nu, :func:`eddy_viscosity`), a pair enters
    with the mean (visc_i + visc_j)/2 (Morris et al.'s form for a variable viscosity) and a wall
    with visc_i, so that nu * lapv is the whole viscous term.

    With ``gpair`` given (one entry per neighbour-list entry), the pass stores the gradient
    factor g(r_ij) (:func:`gradw_factor`) of every pair of a row with a pressure unknown, which
    :func:`assemble_ppe` and :func:`corrector` then read instead of evaluating the kernel again
    (a square root and a division per pair and pass; the same numbers, bit for bit).
    """
    n = pos.shape[0]
    w0 = w_c2(0.0, h)
    bmax = 3.0
    periodic = px > 0.0 or pz > 0.0
    for i in nb.prange(n):
        xi = pos[i, 0]
        zi = pos[i, 1]
        ki = kind[i]
        mob = _in_ppe(ki)
        r_ = mass[i] * w0
        nd = w0
        nf = 0
        lx = 0.0
        lz = 0.0
        m00 = 0.0
        m01 = 0.0
        m11 = 0.0
        a00 = 0.0
        a01 = 0.0
        a11 = 0.0
        has_wall = False
        cgx = 0.0
        cgz = 0.0
        for s in range(start[i], start[i + 1]):
            j = nbr[s]
            dx, dz = _sep(xi, zi, pos, j, periodic, px, pz)
            r2 = dx * dx + dz * dz
            r = math.sqrt(r2)
            w, g = w_and_gradw(r, h)
            if mob and (gradc is not None or gpair is not None):
                gb = gradw_factor(r, h)
                if gpair is not None:
                    gpair[s] = gb
                if gradc is not None:
                    f = mass[j] / rho0 * gb
                    cgx += f * dx
                    cgz += f * dz
            r_ += mass[j] * w
            nd += w
            mobj = _in_ppe(kind[j])
            if mobj:
                nf += 1
            else:
                has_wall = True
            if mob:
                vj = mass[j] / rho0
                # L = sum V grad W (x) (r_j - r_i) = -sum V g r_ij (x) r_ij: the fluid
                # neighbours' part (m) and the walls' (a); linva takes both
                vg = vj * g
                if not mobj:
                    a00 -= vg * dx * dx
                    a01 -= vg * dx * dz
                    a11 -= vg * dz * dz
                else:
                    m00 -= vg * dx * dx
                    m01 -= vg * dx * dz
                    m11 -= vg * dz * dz
                    f = 2.0 * vg * r2 / (r2 + eta2)
                    if visc is not None:
                        f *= 0.5 * (visc[i] + visc[j])
                    lx += f * (vel[i, 0] - vel[j, 0])
                    lz += f * (vel[i, 1] - vel[j, 1])
        if mob and noslip and has_wall:
            # no-slip walls: distance to the face first, then the extrapolated wall velocities
            dface = 1e30
            for s in range(start[i], start[i + 1]):
                j = nbr[s]
                if _in_ppe(kind[j]) or (nrm[j, 0] == 0.0 and nrm[j, 1] == 0.0):
                    continue
                dx, dz = _sep(xi, zi, pos, j, periodic, px, pz)
                dn = -(nrm[j, 0] * dx + nrm[j, 1] * dz) - 0.5 * dx0
                if dn < dface:
                    dface = dn
            dface = max(dface, 0.5 * dx0)
            for s in range(start[i], start[i + 1]):
                j = nbr[s]
                if _in_ppe(kind[j]):
                    continue
                dx, dz = _sep(xi, zi, pos, j, periodic, px, pz)
                r2 = dx * dx + dz * dz
                g = _stored_gradw(gpair, s, r2, h)
                f = 2.0 * mass[j] / rho0 * g * r2 / (r2 + eta2)
                if visc is not None:
                    f *= visc[i]
                dn = -(nrm[j, 0] * dx + nrm[j, 1] * dz)
                beta = min(bmax, 1.0 + max(dn - dface, 0.0) / dface)
                lx += f * beta * vel[i, 0]
                lz += f * beta * vel[i, 1]
        if gradc is not None:
            gradc[i, 0] = cgx
            gradc[i, 1] = cgz
        rho[i] = r_
        numden[i] = nd
        nfluid[i] = nf
        lapv[i, 0] = lx
        lapv[i, 1] = lz
        _inv2(mob, m00, m01, m11, linv, i)
        _inv2(mob, m00 + a00, m01 + a01, m11 + a11, linva, i)


@nb.njit(cache=True, parallel=True)
def eddy_viscosity(pos, vel, kind, mass, start, nbr, h, px, rho0, cs2dx2, nu, nd_min, visc,
                   pz=0.0):
    """Sub-particle-scale (Smagorinsky) eddy viscosity as the ratio visc_i = (nu + nu_t)/nu,
    nu_t = (C_s dx)^2 |S|, ``cs2dx2`` = (C_s dx)^2 (Gotoh, Shibahara & Sakai 2001; Shao &
    Gotoh 2005). |S| = sqrt(2 S:S), S the symmetric part of the velocity gradient
    L^-1 sum_j V_j (v_j - v_i) (x) grad W_ij over the neighbours with a velocity (renormalised,
    exact for linear fields, so that a uniform shear gives its |S| next to a free surface too).
    Walls take no part (their viscous coupling is the no-slip term of :func:`density_pass`);
    particles outside the PPE have visc 1, and so have the free-surface particles, whose number
    density (the sum of :func:`density_pass`, bit for bit) is below ``nd_min`` (beta n0, the
    test of :func:`classify`): their truncated kernel gives a strain rate from one side only,
    and in the thin runup sheet of a dam break its spikes doubled the wall pressure's
    fluctuation."""
    n = pos.shape[0]
    periodic = px > 0.0 or pz > 0.0
    w0 = w_c2(0.0, h)
    for i in nb.prange(n):
        visc[i] = 1.0
        if not _in_ppe(kind[i]):
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        nd = w0
        m00 = 0.0
        m01 = 0.0
        m11 = 0.0
        uxx = 0.0
        uxz = 0.0
        uzx = 0.0
        uzz = 0.0
        for s in range(start[i], start[i + 1]):
            j = nbr[s]
            dx, dz = _sep(xi, zi, pos, j, periodic, px, pz)
            r = math.sqrt(dx * dx + dz * dz)
            w, _ = w_and_gradw(r, h)          # as density_pass sums it, bit for bit
            nd += w
            if not _in_ppe(kind[j]):
                continue
            g = gradw_factor(r, h)
            vj = mass[j] / rho0
            m00 -= vj * g * dx * dx
            m01 -= vj * g * dx * dz
            m11 -= vj * g * dz * dz
            du = vel[j, 0] - vel[i, 0]
            dw = vel[j, 1] - vel[i, 1]
            # sum V (v_j - v_i) grad W, grad W = g (r_i - r_j)
            uxx += vj * g * du * dx
            uxz += vj * g * du * dz
            uzx += vj * g * dw * dx
            uzz += vj * g * dw * dz
        if nd < nd_min:
            continue
        det = m00 * m11 - m01 * m01
        if abs(det) < 1e-12 * max(1e-300, (m00 + m11) * (m00 + m11)):
            continue
        a00 = m11 / det
        a01 = -m01 / det
        a11 = m00 / det
        # rows of grad v (d v_a / d x_b) = M^-1 applied to (u_a x), (u_a z)
        gxx = a00 * uxx + a01 * uxz
        gxz = a01 * uxx + a11 * uxz
        gzx = a00 * uzx + a01 * uzz
        gzz = a01 * uzx + a11 * uzz
        sxz = 0.5 * (gxz + gzx)
        smag = math.sqrt(2.0 * (gxx * gxx + gzz * gzz + 2.0 * sxz * sxz))
        visc[i] = 1.0 + cs2dx2 * smag / nu


@nb.njit(cache=True, inline='always')
def _inv2(mob, m00, m01, m11, out, i):
    """Inverse of the symmetric 2x2 renormalisation matrix, identity where nearly singular."""
    det = m00 * m11 - m01 * m01
    if mob and det > 0.05:
        out[i, 0] = m11 / det
        out[i, 1] = -m01 / det
        out[i, 2] = -m01 / det
        out[i, 3] = m00 / det
    else:
        out[i, 0] = 1.0
        out[i, 1] = 0.0
        out[i, 2] = 0.0
        out[i, 3] = 1.0


@nb.njit(cache=True, parallel=True)
def porous_update(pos, kind, zones, nu, ergun_a, ergun_b, eps, res_a, res_b, sand_eps=1.0,
                  sand_d=1.0):
    """Porosity and Darcy-Forchheimer coefficients of each particle.

    Bed sand (kind SAND) has the bed porosity ``sand_eps`` and grain diameter ``sand_d``
    wherever it is (the bed changes shape as it scours; water in the scour hole must not be
    porous). Every other particle takes them from rectangular ``zones``, rows
    (x0, x1, z0, z1, porosity, grain diameter), the last matching zone winning; outside every
    zone eps = 1, a = b = 0. Ergun (1952) form, per unit mass:
        a = A nu (1 - eps)^2 / (eps^3 d^2),   b = B (1 - eps) / (eps^3 d).
    """
    n = pos.shape[0]
    nzone = zones.shape[0]
    for i in nb.prange(n):
        e = 1.0
        d = 1.0
        if kind[i] == SAND:
            e = sand_eps
            d = sand_d
        else:
            for z in range(nzone):
                x = pos[i, 0]
                zz = pos[i, 1]
                if zones[z, 0] <= x < zones[z, 1] and zones[z, 2] <= zz < zones[z, 3]:
                    e = zones[z, 4]
                    d = zones[z, 5]
        eps[i] = e
        if e < 1.0:
            res_a[i] = ergun_a * nu * (1.0 - e) ** 2 / (e ** 3 * d * d)
            res_b[i] = ergun_b * (1.0 - e) / (e ** 3 * d)
        else:
            res_a[i] = 0.0
            res_b[i] = 0.0


@nb.njit(cache=True, parallel=True)
def predictor(kind, vel, lapv, eps, res_a, res_b, nu, gamma_p, gx, gz, dt, vhat, kcoef):
    """Velocity without pressure, with linearly implicit porous resistance.

    Unified momentum for the Darcy velocity v (Asai et al. 2012; VARANS as in waves2Foam):
        (C_r/eps) dv/dt = -grad P / rho0 + (nu/eps) lap v + g - (a + b |v^n|) v,
        C_r = 1 + gamma_p (1 - eps)/eps.
    With the resistance taken at the new level,
        v^{n+1} = vhat - dt k grad P / rho0,   k = 1 / (C_r/eps + dt (a + b |v^n|)),
        vhat = k ((C_r/eps) v^n + dt ((nu/eps) lap v^n + g)),
    which reproduces the steady Darcy-Forchheimer balance exactly; in free water k = 1 and
    vhat = v^n + dt (nu lap v^n + g).
    """
    n = kind.shape[0]
    for i in nb.prange(n):
        if _in_ppe(kind[i]):
            e = eps[i]
            cre = (1.0 + gamma_p * (1.0 - e) / e) / e
            sp = math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2)
            k = 1.0 / (cre + dt * (res_a[i] + res_b[i] * sp))
            vhat[i, 0] = k * (cre * vel[i, 0] + dt * (nu / e * lapv[i, 0] + gx))
            vhat[i, 1] = k * (cre * vel[i, 1] + dt * (nu / e * lapv[i, 1] + gz))
            kcoef[i] = k
        else:
            vhat[i, 0] = 0.0
            vhat[i, 1] = 0.0
            kcoef[i] = 1.0


@nb.njit(cache=True, parallel=True)
def classify(kind, numden, nfluid, n0, beta, status):
    """PPE row status: free-surface fluid (and fluid with fewer than MIN_FLUID_NEIGHBOURS fluid
    neighbours, e.g. a particle trapped in a wall corner, whose row would be nearly empty while
    its wall term is not) -> DIRICHLET, other fluid -> ACTIVE, walls -> INACTIVE
    (walls enter through the Neumann condition, see :func:`assemble_ppe`). Returns the number of
    Dirichlet rows."""
    n = kind.shape[0]
    nd = 0
    for i in nb.prange(n):
        if _in_ppe(kind[i]):
            if numden[i] < beta * n0 or nfluid[i] < MIN_FLUID_NEIGHBOURS:
                status[i] = DIRICHLET
                nd += 1
            else:
                status[i] = ACTIVE
        else:
            status[i] = INACTIVE
    return nd


@nb.njit(cache=True, parallel=True)
def surface_ramp(kind, numden, nfluid, status, n0, beta, width, soft):
    """Soft free-surface rows (``solver.surface_ramp`` = ``width`` > 0): a Dirichlet row
    (water, bed sand or rock) with (beta - width) n0 <= n < beta n0 and at least
    MIN_FLUID_NEIGHBOURS neighbours with a pressure gets soft_i = (1 - theta)/theta,
    theta = (n/n0 - beta + width)/width in (0, 1]; every other row 0. :func:`assemble_ppe`
    solves a soft row with the interior equation plus soft_i times its diagonal tying it to its
    surface value. Returns the number of soft rows.

    The bed's rows take the ramp too: the top row of a submerged bed sits near the threshold
    where the water above it is thinned (in the vertical jet's bottom corners, beside the
    weirs, n/n0 = 0.950-0.957 after 2 s), and with the hard switch one such row made P = 0
    at 0.7 m depth for a step: the whole pool's pressure fell by 2-4.6 kPa and rose again on
    the next step, every 10-30 steps. A dry bed's top row (n/n0 about 0.6) is below the ramp
    and keeps the plain surface condition."""
    n = kind.shape[0]
    ns = 0
    lo = beta - width
    for i in nb.prange(n):
        soft[i] = 0.0
        if (status[i] == DIRICHLET and width > 0.0
                and nfluid[i] >= MIN_FLUID_NEIGHBOURS):
            theta = (numden[i] / n0 - lo) / width
            if theta > 0.0:
                soft[i] = (1.0 - min(theta, 1.0)) / min(theta, 1.0)
                ns += 1
    return ns


@nb.njit(cache=True, inline='always')
def _wall_normal(i, pos, kind, start, nbr, h, periodic, px, pz, nrm):
    """nrm[i] of :func:`wall_normals`."""
    nx = 0.0
    nz = 0.0
    if not _in_ppe(kind[i]):
        for s in range(start[i], start[i + 1]):
            j = nbr[s]
            if not _in_ppe(kind[j]):
                continue
            dx, dz = _sep(pos[i, 0], pos[i, 1], pos, j, periodic, px, pz)
            w = w_c2(math.sqrt(dx * dx + dz * dz), h)
            nx += w * dx
            nz += w * dz
        a = math.sqrt(nx * nx + nz * nz)
        if a > 0.0:
            nx /= a
            nz /= a
    nrm[i, 0] = nx
    nrm[i, 1] = nz


@nb.njit(cache=True, parallel=True)
def wall_normals(pos, kind, start, nbr, h, px, nrm, pz=0.0):
    """Unit normal of each wall particle pointing from the water into the wall,
    n_w ~ sum_f (r_w - r_f) W_wf over its fluid neighbours (zero where it has none)."""
    periodic = px > 0.0 or pz > 0.0
    for i in nb.prange(pos.shape[0]):
        _wall_normal(i, pos, kind, start, nbr, h, periodic, px, pz, nrm)


@nb.njit(cache=True, parallel=True)
def fill_normals(pos, kind, start, nbr, h, px, normal, missing, nrm, pz=0.0):
    """nrm = the static normals ``normal``, and where ``missing`` (walls built without one)
    the :func:`wall_normals` estimate from the water (one pass, no temporaries)."""
    periodic = px > 0.0 or pz > 0.0
    for i in nb.prange(pos.shape[0]):
        if missing[i]:
            _wall_normal(i, pos, kind, start, nbr, h, periodic, px, pz, nrm)
        else:
            nrm[i, 0] = normal[i, 0]
            nrm[i, 1] = normal[i, 1]


@nb.njit(cache=True, parallel=True)
def split_gravity(pos, kind, vhat, kcoef, rho0, gx, gz, dt, pdir, plin, vstar, pbound):
    """The linear body-force potential P_g = rho0 (gx x + gz z) (``plin``), the predicted
    velocity without its gradient v* = vhat - dt k g (0 on walls, ``vstar``) and the
    Dirichlet values of P - P_g (``pbound``) (:meth:`ISPH._split_gravity`)."""
    for i in nb.prange(pos.shape[0]):
        pl = rho0 * (gx * pos[i, 0] + gz * pos[i, 1])
        plin[i] = pl
        pbound[i] = pdir[i] - pl
        if kind[i] != WALL:
            vstar[i, 0] = vhat[i, 0] - dt * kcoef[i] * gx
            vstar[i, 1] = vhat[i, 1] - dt * kcoef[i] * gz
        else:
            vstar[i, 0] = 0.0
            vstar[i, 1] = 0.0


@nb.njit(cache=True, inline='always')
def _neumann_jump(vhx, vhz, kci, rho0, dt, nx, nz, dx, dz):
    """P_w - P_i across a wall: the projection's Neumann condition
    dP/dn = rho0 (vhat - v_wall) . n / (dt k) applied over the normal distance n . (r_w - r_i)
    (static wall, v_wall = 0; here dx, dz = r_i - r_w). A wall particle whose face the
    particle is not in front of (n . (r_w - r_i) <= 0, e.g. the top layer of a crest seen from
    beside the crest's side face) says nothing about that particle's wall: no jump."""
    dn = -(nx * dx + nz * dz)
    if dn <= 0.0:
        return 0.0
    return rho0 / (dt * kci) * (vhx * nx + vhz * nz) * dn


@nb.njit(cache=True, parallel=True)
def assemble_ppe(pos, kind, mass, start, nbr, status, vhat, kcoef, numden, eps, nrm, h, px,
                 rho0, n0, eta2, alpha, dt, dref, indptr, indices, data, rowlen, nonfinite,
                 rhs, div, pdir, pz=0.0, soft=None, gpair=None):
    """Pass B: divergence of vhat and the PPE as a symmetric positive-definite CSR system.

    Unknowns are the pressures of the fluid particles. Row i (ACTIVE) is the seed equation
    multiplied by -V_i:
        sum_j w_ij (P_i - P_j) = -V_i [rho0/dt <div vhat>_i + alpha eps_i (rho0 - <rho_i>)/dt^2],
        w_ij = -2 V_i V_j k_ij F_ij > 0,
    k_ij = (k_i + k_j)/2 (see the module docstring for why the arithmetic mean),
    i.e. <div(k grad P)>_i = rho0/dt <div vhat>_i + alpha eps_i (rho0 - <rho_i>)/dt^2, which with
    uniform eps and no resistance (k = eps/C_r) is exactly
        <lap P>_i = C_r/eps (rho0/dt <div vhat>_i + alpha eps (rho0 - <rho_i>)/dt^2)
    of Asai et al. (2012). The density <rho_i> is the summation density normalised by its
    lattice value, rho0 n_i / n0 (as MPS uses n0), so that the kernel's own lattice-sum bias
    (about 1 % for Wendland C2 at h = 1.3 dx) does not act as a source.

    Walls: a wall neighbour j of fluid i stands for the pressure the Neumann condition of the
    projection gives there, P_j = P_i + jump_ij (:func:`_neumann_jump`); its Laplacian term
    w_ij (P_i - P_j) = -w_ij jump_ij is known and goes to the right-hand side, so the matrix keeps
    only fluid-fluid couplings and stays symmetric. Walls take part in the number density, but not
    in the divergence (the condition replaces them). Dirichlet neighbours (free surface) have the
    prescribed pressure ``pdir`` (0, or the surface-offset value, see solver.py): they add w_ij to
    the diagonal and w_ij pdir_j to the right-hand side. Dirichlet rows are dref P_i = dref pdir_i,
    inactive rows dref P_i = 0.

    Output layout: row i owns the slots ``indptr[i]`` to ``indptr[i + 1]`` (its neighbour count
    plus one) and writes its nonzero entries at their start, the diagonal first, then its
    couplings in neighbour-list order; ``rowlen[i]`` is how many it wrote and ``nonfinite[i]``
    how many of them are not finite. :meth:`amgcg.CSRArrays.from_rows` packs the rows into
    CSR (an entry that comes out exactly zero is left out, as scipy's ``eliminate_zeros``
    would: the couplings to walls and to Dirichlet rows, and every coupling of a row without an
    unknown).

    Soft rows (``soft`` given, soft_i > 0, :func:`surface_ramp`): Dirichlet rows near the
    threshold solved as unknowns, with the interior equation less its density-relaxation term
    plus c_i (P_i - pdir_i), c_i = soft_i sum_j w_ij: the diagonal grows by c_i and the
    right-hand side by c_i pdir_i (symmetric positive definite still); to their neighbours they
    are unknowns like ACTIVE rows.

    ``gpair``: the pairs' gradient factors stored by :func:`density_pass` (same positions), or
    None to evaluate them here.
    """
    n = pos.shape[0]
    periodic = px > 0.0 or pz > 0.0
    for i in nb.prange(n):
        row = indptr[i]
        xi = pos[i, 0]
        zi = pos[i, 1]
        si = status[i]
        soft_i = soft is not None and soft[i] > 0.0
        solved = si == ACTIVE or soft_i
        vi = mass[i] / rho0
        ki = kcoef[i]
        diag = 0.0
        dv = 0.0
        wall_src = 0.0
        e = row + 1         # the next off-diagonal entry's slot
        bad = 0
        for s in range(start[i], start[i + 1]):
            if not solved:
                break
            j = nbr[s]
            dx, dz = _sep(xi, zi, pos, j, periodic, px, pz)
            r2 = dx * dx + dz * dz
            g = _stored_gradw(gpair, s, r2, h)
            vj = mass[j] / rho0
            if _in_ppe(kind[j]):
                dv -= vj * g * ((vhat[i, 0] - vhat[j, 0]) * dx + (vhat[i, 1] - vhat[j, 1]) * dz)
                kj = kcoef[j]
                w = -2.0 * vi * vj * (0.5 * (ki + kj)) * g * r2 / (r2 + eta2)
                diag += w
                if status[j] == ACTIVE or (soft is not None and soft[j] > 0.0):
                    if w != 0.0:
                        indices[e] = j
                        data[e] = -w
                        e += 1
                        if not np.isfinite(w):
                            bad += 1
                elif status[j] == DIRICHLET:
                    wall_src += w * pdir[j]
            elif kind[i] != INLET:
                # (an inlet's feed rows enter through the wall behind them: that wall is the
                # inflow boundary, moving with them, and says nothing about their pressure;
                # with the static wall's jump a row added under a nozzle's cap, moving away
                # from it at the inflow speed, had P' of about -100 kPa, and the whole tank's
                # pressure fell by a hydrostatic head for the next step)
                w = -2.0 * vi * vj * ki * g * r2 / (r2 + eta2)
                wall_src += w * _neumann_jump(vhat[i, 0], vhat[i, 1], ki, rho0, dt,
                                              nrm[j, 0], nrm[j, 1], dx, dz)
        div[i] = dv
        if si == ACTIVE:
            d = diag
            src = rho0 / dt * dv
            if _is_mobile(kind[i]):
                # density relaxation only where particles can move to relax it (not in the
                # fixed skeleton of bed sand and rock)
                src += alpha * eps[i] * rho0 * (1.0 - numden[i] / n0) / (dt * dt)
            rhs[i] = -vi * src + wall_src
        elif soft_i:
            c = soft[i] * diag
            d = diag + c
            rhs[i] = -vi * rho0 / dt * dv + wall_src + c * pdir[i]
        elif si == DIRICHLET:
            d = dref
            rhs[i] = dref * pdir[i]
        else:
            d = dref
            rhs[i] = 0.0
        if d != 0.0:
            indices[row] = i
            data[row] = d
            if not np.isfinite(d):
                bad += 1
        else:
            # (no row with an unknown has a zero diagonal; kept exact all the same)
            for k in range(row + 1, e):
                indices[k - 1] = indices[k]
                data[k - 1] = data[k]
            e -= 1
        rowlen[i] = e - row
        nonfinite[i] = bad


@nb.njit(cache=True, parallel=True)
def wall_pressure(pos, kind, start, nbr, status, p, h, px, rho0, gx, gz, pw, pz=0.0):
    """Pressure of wall particles, for output only, extrapolated from the fluid (Adami, Hu &
    Adams 2012, J. Comput. Phys. 231, 7057, eq. 27, static wall):

        P_w = (sum_f P_f W_wf + rho0 g . sum_f r_wf W_wf) / sum_f W_wf,   r_wf = r_w - r_f.

    Fluid entries are copied from ``p``.
    """
    n = pos.shape[0]
    periodic = px > 0.0 or pz > 0.0
    for i in nb.prange(n):
        if _in_ppe(kind[i]):
            pw[i] = p[i]
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        num = 0.0
        den = 0.0
        for s in range(start[i], start[i + 1]):
            j = nbr[s]
            if not _in_ppe(kind[j]):
                continue
            dx, dz = _sep(xi, zi, pos, j, periodic, px, pz)
            w = w_c2(math.sqrt(dx * dx + dz * dz), h)
            num += (p[j] + rho0 * (gx * dx + gz * dz)) * w
            den += w
        pw[i] = num / den if den > 0.0 else 0.0


@nb.njit(cache=True, parallel=True)
def corrector(pos, kind, mass, start, nbr, status, p, vhat, kcoef, linv, linva, nrm, h, px,
              rho0, dt, vel, gradp, plin, gsx, gsz, pz=0.0, gpair=None):
    """Pass C: pressure gradient and v^{n+1} = vhat - dt k <grad P>/rho0.

    Interior (ACTIVE) rows: the plain difference gradient of the pressure left after the
    gravity split, P' = P - P_g with P_g = rho0 g_s . r (``plin``; g_s = (gsx, gsz) the split
    body force, zero without the split),
        <grad P>_i = rho0 g_s + sum_j V_j (P'_j - P'_i) grad W_ij
    over the neighbours with a pressure (water, bed sand, rock; not walls: the PPE has already
    put the walls' push into the interior pressures, and giving the walls the values the
    Neumann condition assumed stalled the vertical jet in its supply pipe). P_g's gradient is
    taken exactly (it is linear). P' is not renormalised:
    with a full kernel support the plain difference form is, up to P'_i grad C_i (zero there),
    the negative adjoint of the PPE's divergence sum V_j (v_j - v_i) . grad W_ij, so the
    projection does no net work on the water. The renormalised form (L^-1 applied to the sum)
    is exact for linear fields but is not that adjoint, and its pressure work fed the dam break
    about 4 % of its energy within T = 2 (docs/STABILITY.md). Constant P' with the water at
    rest (still water) gives zero exactly, as before.

    Free-surface (Dirichlet) rows, whose kernel is truncated and whose own P is imposed, keep
    the renormalised gradient of the full P (exact for linear fields): first over the fluid
    neighbours alone, G_f = L_f^-1 sum_f V (P_f - P_i) grad W. Then, next to a wall, over all
    neighbours, where a wall neighbour j carries the pressure that is consistent with the PPE's
    Neumann condition and with the fluid's tangential gradient,
        P_j = P_i + G_f . t_ij + jump_ij,   t_ij = r_ji - (n_j . r_ji) n_j,
    (jump_ij from :func:`_neumann_jump`), renormalised with L over the same set. Their P is
    imposed, so the PPE's Neumann condition never reaches them, and without this stage a thin
    jet runs into a wall (dam-break impact).

    ``gpair``: the pairs' gradient factors stored by :func:`density_pass` (same positions), or
    None to evaluate them here."""
    n = pos.shape[0]
    periodic = px > 0.0 or pz > 0.0
    for i in nb.prange(n):
        if not _in_ppe(kind[i]):
            vel[i, 0] = 0.0
            vel[i, 1] = 0.0
            gradp[i, 0] = 0.0
            gradp[i, 1] = 0.0
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        pi = p[i]
        ki = kcoef[i]
        surface = status[i] == DIRICHLET
        qi = pi - plin[i]
        fx = 0.0
        fz = 0.0
        nwall = 0
        for s in range(start[i], start[i + 1]):
            j = nbr[s]
            if not _in_ppe(kind[j]):
                nwall += 1
                continue
            dx, dz = _sep(xi, zi, pos, j, periodic, px, pz)
            g = _stored_gradw(gpair, s, dx * dx + dz * dz, h)
            if surface:
                f = mass[j] / rho0 * (p[j] - pi) * g
            else:
                f = mass[j] / rho0 * (p[j] - plin[j] - qi) * g
            fx += f * dx
            fz += f * dz
        if not surface:
            ax = rho0 * gsx + fx
            az = rho0 * gsz + fz
        else:
            gfx = linv[i, 0] * fx + linv[i, 1] * fz
            gfz = linv[i, 2] * fx + linv[i, 3] * fz
            ax = gfx
            az = gfz
            if nwall > 0:
                for s in range(start[i], start[i + 1]):
                    j = nbr[s]
                    if _in_ppe(kind[j]):
                        continue
                    dx, dz = _sep(xi, zi, pos, j, periodic, px, pz)
                    g = _stored_gradw(gpair, s, dx * dx + dz * dz, h)
                    nx = nrm[j, 0]
                    nz = nrm[j, 1]
                    dn = -(nx * dx + nz * dz)                   # n . (r_j - r_i)
                    tx = -dx - dn * nx
                    tz = -dz - dn * nz
                    dp = gfx * tx + gfz * tz + _neumann_jump(vhat[i, 0], vhat[i, 1], ki, rho0,
                                                             dt, nx, nz, dx, dz)
                    f = mass[j] / rho0 * dp * g
                    fx += f * dx
                    fz += f * dz
                ax = linva[i, 0] * fx + linva[i, 1] * fz
                az = linva[i, 2] * fx + linva[i, 3] * fz
        gradp[i, 0] = ax
        gradp[i, 1] = az
        c = dt * ki / rho0
        vel[i, 0] = vhat[i, 0] - c * ax
        vel[i, 1] = vhat[i, 1] - c * az


@nb.njit(cache=True, parallel=True)
def advect(pos, vel, kind, dt, px, x0, pz=0.0, z0=0.0):
    """r^{n+1} = r^n + dt v^{n+1} for mobile particles (particles move with the Darcy velocity,
    which conserves their number density because div v_D = 0); periodic wrap along x (and z)."""
    n = pos.shape[0]
    for i in nb.prange(n):
        if _is_mobile(kind[i]):
            pos[i, 0] = _wrap(pos[i, 0] + dt * vel[i, 0], px, x0)
            pos[i, 1] = _wrap(pos[i, 1] + dt * vel[i, 1], pz, z0)


@nb.njit(cache=True, parallel=True)
def surface_pressure(pos, kind, mass, start, nbr, status, h, px, rho0, grav, dx0, gradc, pdir,
                     pz=0.0):
    """Dirichlet value of free-surface particles, the hydrostatic pressure half a spacing below
    an upward-facing surface: pdir_i = rho0 g max(0, n_z) dx0/2, with the outward normal
    n = -grad C / |grad C|, grad C_i = sum_j V_j grad_i W_ij (it points into the water).
    ``gradc`` is written for every mobile particle; pdir is 0 on all other rows."""
    n = pos.shape[0]
    periodic = px > 0.0 or pz > 0.0
    for i in nb.prange(n):
        gx = 0.0
        gz = 0.0
        if _in_ppe(kind[i]):
            for s in range(start[i], start[i + 1]):
                j = nbr[s]
                dx, dz = _sep(pos[i, 0], pos[i, 1], pos, j, periodic, px, pz)
                f = mass[j] / rho0 * gradw_factor(math.sqrt(dx * dx + dz * dz), h)
                gx += f * dx
                gz += f * dz
        gradc[i, 0] = gx
        gradc[i, 1] = gz
        pdir[i] = _surface_value(status[i], gx, gz, rho0, grav, dx0)


@nb.njit(cache=True, inline='always')
def _surface_value(si, gx, gz, rho0, grav, dx0):
    """pdir of :func:`surface_pressure` for one row (status ``si``, colour gradient gx, gz)."""
    a = math.sqrt(gx * gx + gz * gz)
    if si == DIRICHLET and a > 0.0:
        return rho0 * grav * max(0.0, -gz / a) * 0.5 * dx0
    return 0.0


@nb.njit(cache=True, parallel=True)
def surface_values(status, gradc, rho0, grav, dx0, pdir):
    """pdir of :func:`surface_pressure` from a colour gradient already summed
    (:func:`density_pass` with ``gradc``)."""
    for i in nb.prange(status.shape[0]):
        pdir[i] = _surface_value(status[i], gradc[i, 0], gradc[i, 1], rho0, grav, dx0)


@nb.njit(cache=True, parallel=True)
def shift_particles(pos, vel, kind, mass, start, nbr, status, h, px, x0, rho0, dt, coef, dx0,
                    shift, pz=0.0, z0=0.0):
    """Fickian particle shifting (Lind, Xu, Stansby & Rogers 2012, J. Comput. Phys. 231, 1499;
    diffusion coefficient of Skillen, Lind, Stansby & Rogers 2013, CMAME 265, 163):

        dr_i = -D grad C_i,   grad C_i = sum_j V_j [1 + R (W_ij / W(dx0))^4] grad_i W_ij,
        D = coef h |v_i| dt,  R = APR = 0.2,

    which moves particles from crowded to sparse regions and so stops the streamwise clustering
    and the voids that otherwise open in ISPH flows. The anti-pairing weight in brackets (Lind et
    al.'s, also PySPH's FickianShift) grows steeply for pairs closer than a spacing; without it
    the strained lattice of a Taylor-Green vortex collapsed into particle pairs (number density
    above its lattice value everywhere, velocity error 12 %) and the kinetic energy was 9-22 %
    low at t = L/U (docs/STABILITY.md). On free-surface (Dirichlet) particles only
    the component tangential to the surface (normal -grad C / |grad C|) is kept, so the surface
    does not diffuse. The shift is capped at dx0/5 per step; walls take part in grad C (they keep
    particles off), but do not move. Writes ``shift`` and applies it to ``pos``."""
    n = pos.shape[0]
    periodic = px > 0.0 or pz > 0.0
    cap = 0.2 * dx0
    iwdx = 1.0 / w_c2(dx0, h)
    for i in nb.prange(n):
        shift[i, 0] = 0.0
        shift[i, 1] = 0.0
        if not _is_mobile(kind[i]):
            continue
        gx = 0.0
        gz = 0.0
        # anti-pairing in the bulk only: next to a wall, whose particles stay on their lattice,
        # it would weigh the crowded water above the wall and push particles onto the face; its
        # sum is kept apart and added where no neighbour is a wall (one pass over the pairs:
        # a first pass looking for walls cost 10-12 % of this kernel)
        wall = False
        ax = 0.0
        az = 0.0
        for s in range(start[i], start[i + 1]):
            j = nbr[s]
            wall |= not _in_ppe(kind[j])
            dx, dz = _sep(pos[i, 0], pos[i, 1], pos, j, periodic, px, pz)
            w, g = w_and_gradw(math.sqrt(dx * dx + dz * dz), h)
            q = w * iwdx
            f = mass[j] / rho0 * g
            gx += f * dx
            gz += f * dz
            fa = f * (q * q * q * q)
            ax += fa * dx
            az += fa * dz
        if not wall:
            gx += APR * ax
            gz += APR * az
        if status[i] == DIRICHLET:
            a = math.sqrt(gx * gx + gz * gz)
            if a > 0.0:
                nx = gx / a
                nz = gz / a
                d = gx * nx + gz * nz
                gx -= d * nx
                gz -= d * nz
        dcoef = coef * h * math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2) * dt
        sx = -dcoef * gx
        sz = -dcoef * gz
        m = math.sqrt(sx * sx + sz * sz)
        if m > cap:
            sx *= cap / m
            sz *= cap / m
        shift[i, 0] = sx
        shift[i, 1] = sz
    for i in nb.prange(n):
        pos[i, 0] = _wrap(pos[i, 0] + shift[i, 0], px, x0)
        pos[i, 1] = _wrap(pos[i, 1] + shift[i, 1], pz, z0)


@nb.njit(cache=True, parallel=True)
def wall_guard(pos, vel, kind, start, nbr, nrm, dx, gap, px, pz=0.0):
    """Keep mobile particles in front of wall faces (a safeguard, counted and reported).

    A wall particle j with normal n_j (into the wall) has its face dx/2 in front of it, so the
    distance of particle i from that face is d = n_j . (r_j - r_i) - dx/2. Where d < gap, i is
    moved back along -n_j to d = gap and its velocity component into the wall is removed
    (an inelastic collision, as in the MPS collision model of Koshizuka's group). Returns
    ``(corrected, crossed)``: the number of particles moved back, and among them those found
    more than half a spacing behind a face (d < -dx/2: the particle centre had reached the
    first layer of wall particles, a wall crossing; slightly negative d also occurs in front of
    the diagonal normals of corner particles, and is not counted). ``nrm`` should be the walls'
    geometric normals: a wall particle with a zero normal (the diagonal of a convex corner) is
    not tested. With a healthy pressure field both counts stay near zero. A particle closer
    than ``gap`` by less than GUARD_SLACK dx is left alone: one the guard has put at the gap and
    that rests against the face there (a droplet sliding down the outside of the dam-break tank
    for 28 time units) is not corrected, and counted, again on every step for drifts of 1e-4 dx.
    """
    n = pos.shape[0]
    periodic = px > 0.0 or pz > 0.0
    hits = np.zeros(n, np.int64)
    behind = np.zeros(n, np.int64)
    for i in nb.prange(n):
        if not _is_mobile(kind[i]):
            continue
        worst = gap
        bx = 0.0
        bz = 0.0
        for s in range(start[i], start[i + 1]):
            j = nbr[s]
            # only wall particles the particle actually faces (laterally within one spacing);
            # the kind is tested here, before the call: with the test left to the inlined
            # _face_gap the loop ran 6-7 times slower (jet twin, one thread: 318 -> 47 us)
            if kind[j] != WALL:
                continue
            d = _face_gap(pos, kind, nrm, i, j, dx, periodic, px, pz)
            if d < worst:
                worst = d
                bx = nrm[j, 0]
                bz = nrm[j, 1]
        if worst < gap - GUARD_SLACK * dx:
            shift = gap - worst
            pos[i, 0] -= shift * bx
            pos[i, 1] -= shift * bz
            vn = vel[i, 0] * bx + vel[i, 1] * bz
            if vn > 0.0:
                vel[i, 0] -= vn * bx
                vel[i, 1] -= vn * bz
            hits[i] = 1
            if worst < -0.5 * dx:
                behind[i] = 1
    return hits.sum(), behind.sum()


@nb.njit(cache=True, inline='always')
def _bed_normal(i, pos, kind, start, nbr, h, periodic, px, pz):
    """-grad of the fixed porous particles' (bed sand, rock) kernel sum at particle i, not
    normalised: the bed's outward normal there (:func:`bed_guard`)."""
    cx = 0.0
    cz = 0.0
    for s in range(start[i], start[i + 1]):
        j = nbr[s]
        kj = kind[j]
        if kj != SAND and kj != ROCK:
            continue
        ddx, ddz = _sep(pos[i, 0], pos[i, 1], pos, j, periodic, px, pz)
        g = gradw_factor(math.sqrt(ddx * ddx + ddz * ddz), h)
        cx -= g * ddx
        cz -= g * ddz
    return cx, cz


@nb.njit(cache=True, parallel=True)
def bed_guard(pos, vel, kind, start, nbr, gap, h, px, pz=0.0, nrm=None, dx=0.0,
              wall_gap=0.0):
    """Keep moving particles at least ``gap`` from the centres of the fixed porous particles
    (bed sand, rock), whose skeleton water cannot enter as particles: a moving particle
    closer than that is moved back along the line of centres and loses its velocity into the
    bed: the component along the bed's outward normal at the particle, -grad of the porous
    particles' kernel sum (smoothing length ``h``) at it (the push's direction where that
    vanishes). Returns the number of particles corrected. The
    positions are updated after the loop (gather, deterministic).

    Only the normal component goes, not the one along the line of centres: the bed is a
    lattice of grains a spacing apart, and water sliding over it touches a grain ahead of it
    on the diagonal, whose line of centres points against the flow; removing the velocity
    along it was a drag of lattice-sized roughness (the spacing, not the grains' 2.5 d) on
    every such touch. In the pipeline case's tunnel it slowed the gap flow from 0.33 to
    0.13 m/s over 10 s with an unchanged pressure difference across the pipe (2026-12-25).

    With the walls' geometric normals ``nrm`` (and the spacing ``dx``), the move never takes a
    particle closer than ``wall_gap`` to a wall face it faces (:func:`wall_guard`'s test, which
    runs before): its component into that wall is cut to what the gap leaves. Without that,
    water at a wall's foot beside the bed (the sand's first column is dx/2 from the face) was
    pushed into the wall by the bed and back out by the wall guard on every step, and sank
    between them into the bed: in the jet twin one particle took 2,411 of the wall guard's
    3,535 corrections in 40 s, held at the saddle between two grains a spacing below the bed
    surface."""
    n = pos.shape[0]
    periodic = px > 0.0 or pz > 0.0
    walls = nrm is not None
    hits = np.zeros(n, np.int64)
    shift = np.zeros((n, 2))
    bnrm = np.zeros((n, 2))
    for i in nb.prange(n):
        if not _is_mobile(kind[i]):
            continue
        sx = 0.0
        sz = 0.0
        for s in range(start[i], start[i + 1]):
            j = nbr[s]
            kj = kind[j]
            if kj != SAND and kj != ROCK:
                continue
            ddx, ddz = _sep(pos[i, 0], pos[i, 1], pos, j, periodic, px, pz)
            d = math.sqrt(ddx * ddx + ddz * ddz)
            if d < gap and d > 0.0:
                sx += (gap - d) * ddx / d
                sz += (gap - d) * ddz / d
        if sx != 0.0 or sz != 0.0:
            # the bed's normal, for the few particles moved (not every particle every step)
            cx, cz = _bed_normal(i, pos, kind, start, nbr, h, periodic, px, pz)
            c = math.sqrt(cx * cx + cz * cz)
            if c > 0.0:
                bnrm[i, 0] = cx / c
                bnrm[i, 1] = cz / c
            else:
                a = math.sqrt(sx * sx + sz * sz)
                bnrm[i, 0] = sx / a
                bnrm[i, 1] = sz / a
        if walls and (sx != 0.0 or sz != 0.0):
            for s in range(start[i], start[i + 1]):
                j = nbr[s]
                if kind[j] != WALL:
                    continue
                d = _face_gap(pos, kind, nrm, i, j, dx, periodic, px, pz)
                if d == math.inf:
                    continue
                nx = nrm[j, 0]
                nz = nrm[j, 1]
                into = sx * nx + sz * nz
                room = max(d - wall_gap, 0.0)
                if into > room:
                    sx -= (into - room) * nx
                    sz -= (into - room) * nz
        if sx != 0.0 or sz != 0.0:
            shift[i, 0] = sx
            shift[i, 1] = sz
            hits[i] = 1
    for i in nb.prange(n):
        if hits[i]:
            sx = shift[i, 0]
            sz = shift[i, 1]
            pos[i, 0] += sx
            pos[i, 1] += sz
            bx = bnrm[i, 0]
            bz = bnrm[i, 1]
            vn = vel[i, 0] * bx + vel[i, 1] * bz
            if vn < 0.0:
                vel[i, 0] -= vn * bx
                vel[i, 1] -= vn * bz
    return hits.sum()


@nb.njit(cache=True, parallel=True)
def max_speed(vel, kind):
    n = kind.shape[0]
    best = np.zeros(n)
    for i in nb.prange(n):
        if _is_mobile(kind[i]):
            best[i] = math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2)
    return best.max() if n else 0.0


@nb.njit(cache=True, parallel=True)
def surface_xsph(pos, vel, kind, mass, start, nbr, status, h, px, rho0, eps_x, pz=0.0):
    """Velocity smoothing of free-surface particles (XSPH, Monaghan 1989, J. Comput. Phys. 82,
    1, applied to the velocity itself):

        v_i <- v_i + eps_x sum_j V_j W_ij (v_j - v_i) / sum_j V_j W_ij   (j mobile, self included)

    on free-surface (Dirichlet) rows only. Their pressure is prescribed, so nothing in the
    projection damps a grid-scale oscillation of the surface row (neighbouring surface
    particles moving vertically in opposite directions); without damping it grew until a
    squeezed surface particle was solved as an interior row and fell into the water (the still
    tank boiled). The smoothing removes that relative motion in a few steps and leaves a
    uniform surface velocity unchanged. Gather, then apply (deterministic)."""
    n = pos.shape[0]
    periodic = px > 0.0 or pz > 0.0
    dv = np.zeros((n, 2))
    w0 = w_c2(0.0, h)
    for i in nb.prange(n):
        if not _is_mobile(kind[i]) or status[i] != DIRICHLET:
            continue
        sx = 0.0
        sz = 0.0
        sw = w0 * mass[i] / rho0
        for s in range(start[i], start[i + 1]):
            j = nbr[s]
            if not _is_mobile(kind[j]):
                continue
            dx, dz = _sep(pos[i, 0], pos[i, 1], pos, j, periodic, px, pz)
            w = w_c2(math.sqrt(dx * dx + dz * dz), h) * mass[j] / rho0
            sx += w * (vel[j, 0] - vel[i, 0])
            sz += w * (vel[j, 1] - vel[i, 1])
            sw += w
        dv[i, 0] = eps_x * sx / sw
        dv[i, 1] = eps_x * sz / sw
    for i in nb.prange(n):
        vel[i, 0] += dv[i, 0]
        vel[i, 1] += dv[i, 1]


# one-thread copies of the parallel kernels above, same names (ISPH uses them below
# solver.serial_below particles; :mod:`serial`)
SERIAL = serial_namespace(sys.modules[__name__])
