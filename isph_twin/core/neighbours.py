"""Cell-linked-list neighbour search (numba, parallel, O(N)).

Particles are binned into square cells of side >= the cut-off radius ``rc`` by a counting sort;
each particle then scans the 3 x 3 block of cells around its own. The result is a full
(both-direction) neighbour list in CSR form (uint32 neighbour indices: half the memory traffic
of int64, and unsigned, so numba's negative-index wrap-around test drops out of every pass; N and
the pair count must stay below 2^31): the neighbours of i are
``nbr[start[i]:start[i + 1]]`` (self excluded), in a deterministic order. A full list lets every
later pass gather without write conflicts, and its pattern is the pattern of the PPE matrix.

Periodicity along x (period ``px`` > 0) and along z (period ``pz`` > 0, for a doubly periodic
box) uses the minimum-image convention; a period must span at least three cells.
"""

import types

import numba as nb
import numpy as np

from .serial import serial_namespace


@nb.njit(cache=True)
def min_image(d, px):
    """Minimum-image separation along a periodic axis (px <= 0: not periodic)."""
    if px > 0.0:
        d -= px * np.rint(d / px)
    return d


@nb.njit(cache=True)
def _bin(pos, x0, z0, cell, cell_z, nx, nz, px, pz):
    n = pos.shape[0]
    cell_of = np.empty(n, np.int64)
    counts = np.zeros(nx * nz + 1, np.int64)
    for i in range(n):
        xi = pos[i, 0] - x0
        if px > 0.0:
            xi -= px * np.floor(xi / px)
        zi = pos[i, 1] - z0
        if pz > 0.0:
            zi -= pz * np.floor(zi / pz)
        cx = int(xi / cell)
        cz = int(zi / cell_z)
        cx = min(max(cx, 0), nx - 1)
        cz = min(max(cz, 0), nz - 1)
        c = cz * nx + cx
        cell_of[i] = c
        counts[c + 1] += 1
    for c in range(nx * nz):
        counts[c + 1] += counts[c]
    cell_start = counts.copy()
    fill = counts[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1
    return cell_of, cell_start, order


@nb.njit(cache=True, inline='always')
def _wrapped(x, origin, period):
    """x wrapped into [origin, origin + period) (period <= 0: x)."""
    if period > 0.0:
        return x - period * np.floor((x - origin) / period)
    return x


@nb.njit(cache=True, inline='always')
def _across(c, nc, x, period):
    """Cell c of a periodic axis of nc cells, and the particle's coordinate x as the cell's
    particles see it: a cell past either end is the one a period away, seen with x shifted
    by the period (the minimum image)."""
    if c < 0:
        return c + nc, x + period
    if c >= nc:
        return c - nc, x - period
    return c, x


@nb.njit(cache=True, parallel=True)
def _gather(pos, order, spos, x0, px, z0, pz):
    """Positions in cell order, so the scan reads each cell's particles contiguously; along a
    periodic axis wrapped into the period from the origin (as :func:`_bin` bins them)."""
    for s in nb.prange(order.shape[0]):
        j = order[s]
        spos[s, 0] = _wrapped(pos[j, 0], x0, px)
        spos[s, 1] = _wrapped(pos[j, 1], z0, pz)


@nb.njit(cache=True, parallel=True)
def _scan(pos, spos, cell_of, cell_start, order, nx, nz, x0, px, z0, pz, rc, width, tmp, cnt,
          regular):
    """The neighbours of every particle into ``tmp`` (its first ``width`` columns; it has one
    more, a spill column; ``cnt`` counts all). For a particle that is not ``regular`` the
    test is branch-free: each candidate is written at slot k, which only a neighbour advances
    (the distance test is passed by about a third of the candidates, in no pattern a branch
    predictor learns among moving particles, and a mispredicted branch cost more than the
    test: jet twin, 2,500 particles, one thread, scan 700 -> 450 us); the spill column takes
    the writes once the capacity is full, so no neighbour already stored is overwritten, and a
    count beyond the capacity makes the caller scan again, wider. For a ``regular`` particle
    (on a fixed lattice, whose neighbourhoods repeat) the branch is the faster (the seawall
    twin's dry ground: 250 against 340 us branch-free). Each row of the 3 x 3 block is read
    as runs of cell order: one run of its three cells, which are contiguous in cell order,
    or, along a periodic x, one run per cell; a cell across a period is read with the particle
    shifted by the period (the minimum image: cells are at least rc wide, a period at least
    three cells long, and the positions are taken wrapped into the period). The two loops are
    written out here once (through inlined helpers, with the minimum image taken per
    candidate, they took 20-25 % longer: one thread, jet twin 459 -> 396 us, seawall twin's
    dry ground 243 -> 196 us). ``regular``: empty, or one flag per
    particle."""
    n = pos.shape[0]
    rc2 = rc * rc
    periodic = px > 0.0
    periodic_z = pz > 0.0
    last = width        # tmp has width + 1 columns: the last one is the branch-free spill
    flags = regular.shape[0] == n
    for i in nb.prange(n):
        c = cell_of[i]
        cx = c % nx
        cz = c // nx
        xi = _wrapped(pos[i, 0], x0, px)
        zi = _wrapped(pos[i, 1], z0, pz)
        branch = flags and regular[i]
        k = 0
        for dz in range(-1, 2):
            jz = cz + dz
            zo = zi
            if periodic_z:
                jz, zo = _across(jz, nz, zi, pz)
            elif jz < 0 or jz >= nz:
                continue
            row = jz * nx
            for r in range(3 if periodic else 1):
                xo = xi
                if periodic:
                    jx, xo = _across(cx + r - 1, nx, xi, px)
                    lo = cell_start[row + jx]
                    hi = cell_start[row + jx + 1]
                else:
                    lo = cell_start[row + max(cx - 1, 0)]
                    hi = cell_start[row + min(cx + 1, nx - 1) + 1]
                if branch:
                    for s in range(lo, hi):
                        ddx = xo - spos[s, 0]
                        ddz = zo - spos[s, 1]
                        if ddx * ddx + ddz * ddz < rc2:
                            j = order[s]
                            if j != i:
                                if k < last:
                                    tmp[i, k] = j
                                k += 1
                else:
                    for s in range(lo, hi):
                        ddx = xo - spos[s, 0]
                        ddz = zo - spos[s, 1]
                        j = order[s]
                        near = (ddx * ddx + ddz * ddz < rc2) and j != i
                        tmp[i, min(k, last)] = j
                        k += near
        cnt[i] = k


@nb.njit(cache=True, parallel=True)
def _compact(tmp, cnt):
    n = cnt.shape[0]
    start = np.empty(n + 1, np.int32)
    start[0] = 0
    for i in range(n):
        start[i + 1] = start[i] + cnt[i]
    nbr = np.empty(start[n], np.uint32)
    for i in nb.prange(n):
        s = start[i]
        for k in range(cnt[i]):
            nbr[s + k] = tmp[i, k]
    return start, nbr


@nb.njit(cache=True)
def _minmax(pos):
    lo = pos[0].copy()
    hi = pos[0].copy()
    for i in range(1, pos.shape[0]):
        for a in range(2):
            v = pos[i, a]
            if v < lo[a]:
                lo[a] = v
            elif v > hi[a]:
                hi[a] = v
    return lo, hi


class CellGrid:
    """Geometry of the cell grid for one search.

    ``extent`` (x0, x1, z0, z1) bounds the grid: particles beyond it are binned into the border
    cells (still found by the distance test), so one runaway particle cannot inflate the grid.
    Cells are ``cell`` wide and ``cell_z`` high (both rc, or a period's length over its number
    of cells).
    """

    def __init__(self, pos, rc, px=0.0, x0=None, extent=None, pz=0.0, z0=None):
        lo, hi = _minmax(pos) if pos.shape[0] else (np.zeros(2), np.zeros(2))
        if extent is not None:
            lo = np.maximum(lo, (extent[0], extent[2]))
            hi = np.minimum(hi, (extent[1], extent[3]))
            hi = np.maximum(hi, lo)
        self.x0, self.cell, self.nx = self._axis(lo[0], hi[0], rc, px, x0)
        self.z0, self.cell_z, self.nz = self._axis(lo[1], hi[1], rc, pz, z0)

    @staticmethod
    def _axis(lo, hi, rc, period, origin):
        """(origin, cell size, number of cells) along one axis."""
        if period > 0.0:
            n = int(np.floor(period / rc * (1.0 + 1e-12)))
            if n < 3:
                raise ValueError(f'periodic length {period} must be at least 3 cut-off radii '
                                 f'({rc})')
            return float(origin if origin is not None else 0.0), period / n, n
        origin = float(lo) - 1e-9
        return origin, rc, int((hi - origin) / rc) + 1


def scratch(work, name, shape, dtype):
    """A scratch array of ``shape`` from ``work`` (a dict kept by the caller), reused between
    calls: fresh pages cost a page fault each, which doubled the neighbour scan's time and
    added 1.6 ms to a 30k-particle PPE assembly. The stored array has 25 % spare rows, so a
    particle count that changes by a few from step to step (inlets, outlets) or a matrix whose
    entries do (the PPE) does not re-allocate it; the result is its leading ``shape[0]`` rows
    (C-contiguous). Without ``work``, a new array."""
    shape = tuple(int(d) for d in shape)
    if work is None:
        return np.empty(shape, dtype)
    a = work.get(name)
    if a is None or a.dtype != dtype or a.shape[1:] != shape[1:] or a.shape[0] < shape[0]:
        a = work[name] = np.empty((shape[0] + shape[0] // 4 + 16,) + shape[1:], dtype)
    return a[:shape[0]]


def neighbour_list(pos, rc, px=0.0, x0=0.0, width=48, extent=None, work=None, pz=0.0, z0=0.0,
                   serial=False, regular=None):
    """Return ``(start, nbr, cell_of)`` for positions ``pos`` (N x 2), cut-off ``rc``.

    ``width`` is the initial per-particle capacity; it grows automatically when exceeded.
    ``work`` (a dict kept by the caller) holds scratch buffers between calls. ``px``/``x0`` and
    ``pz``/``z0``: periods (0: not periodic) and origins of x and z. ``serial``: one thread
    (the same list; :mod:`serial`). ``regular``: optional flags of the particles on a fixed
    lattice (walls, bed), which are scanned the way that suits them (:func:`_scan`; the same
    list either way).
    """
    k = SERIAL if serial else _PARALLEL
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    n = pos.shape[0]
    g = CellGrid(pos, rc, px, x0, extent, pz, z0)
    cell_of, cell_start, order = _bin(pos, g.x0, g.z0, g.cell, g.cell_z, g.nx, g.nz,
                                      float(px), float(pz))
    cnt = scratch(work, 'cnt', (n,), np.int64)
    spos = scratch(work, 'spos', pos.shape, np.float64)
    k._gather(pos, order, spos, g.x0, float(px), g.z0, float(pz))
    if work is not None:
        width = max(width, work.get('width', width))
    while True:
        tmp = scratch(work, 'tmp', (n, width + 1), np.uint32)
        k._scan(pos, spos, cell_of, cell_start, order, g.nx, g.nz, g.x0, float(px), g.z0,
                float(pz), rc, width, tmp, cnt, _NO_FLAGS if regular is None else regular)
        m = int(cnt.max()) if n else 0
        if m <= width:
            break
        width = m + 8
    if work is not None:
        work['width'] = width
    start, nbr = k._compact(tmp, cnt)
    return start, nbr, cell_of


_NO_FLAGS = np.zeros(0, np.bool_)

# the parallel kernels of the search, and their one-thread copies (:mod:`serial`)
_PARALLEL = types.SimpleNamespace(_gather=_gather, _scan=_scan, _compact=_compact)
SERIAL = serial_namespace(_PARALLEL)


def cell_order(pos, rc, px=0.0, x0=0.0, extent=None, pz=0.0, z0=0.0):
    """A permutation that sorts particles by cell (row-major), stable within a cell."""
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    g = CellGrid(pos, rc, px, x0, extent, pz, z0)
    _, _, order = _bin(pos, g.x0, g.z0, g.cell, g.cell_z, g.nx, g.nz, float(px), float(pz))
    return order


@nb.njit(cache=True)
def nearest(pos, points, rc):
    """For each of ``points`` (P x 2) the index of the nearest of ``pos`` (N x 2) within
    ``rc``, -1 where none is (not periodic). One pass over ``pos`` picks the candidates in
    the points' bounding box widened by rc, then a direct search among them: for the few
    particles an inlet adds, next to the others."""
    m = points.shape[0]
    out = np.full(m, -1, np.int64)
    if m == 0:
        return out
    x0 = points[0, 0]
    x1 = x0
    z0 = points[0, 1]
    z1 = z0
    for k in range(1, m):
        x0 = min(x0, points[k, 0])
        x1 = max(x1, points[k, 0])
        z0 = min(z0, points[k, 1])
        z1 = max(z1, points[k, 1])
    cand = np.empty(pos.shape[0], np.int64)
    c = 0
    for i in range(pos.shape[0]):
        x = pos[i, 0]
        z = pos[i, 1]
        if x > x0 - rc and x < x1 + rc and z > z0 - rc and z < z1 + rc:
            cand[c] = i
            c += 1
    rc2 = rc * rc
    for k in range(m):
        best = rc2
        for q in range(c):
            i = cand[q]
            dx = points[k, 0] - pos[i, 0]
            dz = points[k, 1] - pos[i, 1]
            d2 = dx * dx + dz * dz
            if d2 < best:
                best = d2
                out[k] = i
    return out


def brute_force_pairs(pos, rc, px=0.0, pz=0.0):
    """Numpy O(N^2) reference: set of ordered pairs (i, j), i != j, with |r_ij| < rc."""
    d = pos[:, None, :] - pos[None, :, :]
    if px > 0.0:
        d[..., 0] -= px * np.rint(d[..., 0] / px)
    if pz > 0.0:
        d[..., 1] -= pz * np.rint(d[..., 1] / pz)
    r2 = np.einsum('ijk,ijk->ij', d, d)
    np.fill_diagonal(r2, np.inf)
    i, j = np.nonzero(r2 < rc * rc)
    return set(zip(i.tolist(), j.tolist()))
