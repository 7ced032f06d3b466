"""Conjugate gradients preconditioned by an AMG V-cycle, the whole loop in numba.

The hierarchy (interpolation P_k, restriction R_k = P_k^T, Galerkin coarse operators A_k) comes
from pyamg's classical Ruge-Stueben setup (Ruge & Stueben 1987; pyamg, Bell, Olson & Schroder,
J. Open Source Softw. 2022): its C++ kernels (strength, splitting, interpolation) called
directly by :func:`rs_hierarchy`, which does the bookkeeping between them in numba and builds
the same hierarchy as ``pyamg.ruge_stuben_solver`` in about half the time. Only the cycle and
the Krylov loop are ours: pyamg's own cycle pays Python overhead on every level of every
iteration (NOTES-performance: 12 ms per iteration at 114k inside a step loop), which here is
gone.

V-cycle (one, as the preconditioner z = M r): on each level nu damped-Jacobi sweeps (weight
OMEGA_FINE on the finest level, the hierarchy's omega below) from a zero guess, restriction of
the residual, an exact solve on the coarsest level (dense inverse), then interpolation and nu
damped-Jacobi sweeps again. Jacobi is symmetric and the pre- and post-smoothing are the same,
and R = P^T, so M is symmetric positive definite and CG applies.
Jacobi sweeps are parallel (the Gauss-Seidel of pyamg is sequential).

The finest level always uses the current step's matrix; coarse levels may come from an older
matrix of the same size (the hierarchy is reused for several steps).

Arrays of all levels are packed into flat arrays with per-level offsets, so one numba function
runs the whole solve.
"""

import numba as nb
import numpy as np
from pyamg import amg_core
import scipy.linalg
import scipy.sparse as sp

from .serial import serial_variant

# Below this many rows a level runs serially: a parallel region costs more in thread start-up
# and barriers than the work it would split.
SERIAL_BELOW = 20000

# Jacobi weight on the finest level (the coarse levels keep the hierarchy's omega, 2/3). The
# PPE's rows are weakly diagonally dominant (each row's diagonal is the sum of its couplings
# to unknowns, plus those to Dirichlet rows; sph.assemble_ppe), so the eigenvalues of D^-1 A
# lie in [0, 2] and any weight below 1 keeps the V-cycle symmetric positive definite; 0.9 is
# near the optimal smoothing weight of wide 2-D Laplacian stencils (8/9 for the 9-point one).
# Measured on one thread, after 3 s: jet twin 9.3 -> 7.8 PPE iterations a step, seawall twin
# 8.7 -> 6.8 (2/3 on every level before; 0.9 on the coarse levels too changed nothing more).
OMEGA_FINE = 0.9


@nb.njit(cache=True, parallel=True)
def _spmv_p(ip, ix, dv, x, y):
    for i in nb.prange(y.shape[0]):
        s = 0.0
        for k in range(ip[i], ip[i + 1]):
            s += dv[k] * x[ix[k]]
        y[i] = s


@nb.njit(cache=True)
def _spmv_s(ip, ix, dv, x, y):
    for i in range(y.shape[0]):
        s = 0.0
        for k in range(ip[i], ip[i + 1]):
            s += dv[k] * x[ix[k]]
        y[i] = s


@nb.njit(cache=True)
def _spmv(ip, ix, dv, x, y):
    """y = A x for CSR (ip, ix unsigned, dv); x, y may be views into work vectors."""
    if y.shape[0] < SERIAL_BELOW:
        _spmv_s(ip, ix, dv, x, y)
    else:
        _spmv_p(ip, ix, dv, x, y)


@nb.njit(cache=True, parallel=True)
def _jacobi_p(ip, ix, dv, dinv, omega, b, x, t):
    for i in nb.prange(b.shape[0]):
        s = b[i]
        for k in range(ip[i], ip[i + 1]):
            s -= dv[k] * x[ix[k]]
        t[i] = s
    for i in nb.prange(b.shape[0]):
        x[i] += omega * dinv[i] * t[i]


@nb.njit(cache=True)
def _jacobi_s(ip, ix, dv, dinv, omega, b, x, t):
    for i in range(b.shape[0]):
        s = b[i]
        for k in range(ip[i], ip[i + 1]):
            s -= dv[k] * x[ix[k]]
        t[i] = s
    for i in range(b.shape[0]):
        x[i] += omega * dinv[i] * t[i]


@nb.njit(cache=True)
def _smooth(ip, ix, dv, dinv, omega, nu, b, x, t, from_zero):
    """nu damped-Jacobi sweeps x += omega D^-1 (b - A x); the first from x = 0 if asked."""
    n = b.shape[0]
    k0 = 0
    if from_zero:
        for i in range(n):
            x[i] = omega * dinv[i] * b[i]
        k0 = 1
    for _ in range(k0, nu):
        if n < SERIAL_BELOW:
            _jacobi_s(ip, ix, dv, dinv, omega, b, x, t)
        else:
            _jacobi_p(ip, ix, dv, dinv, omega, b, x, t)


@nb.njit(cache=True, parallel=True)
def _residual_p(ip, ix, dv, b, x, r):
    for i in nb.prange(b.shape[0]):
        s = b[i]
        for k in range(ip[i], ip[i + 1]):
            s -= dv[k] * x[ix[k]]
        r[i] = s


@nb.njit(cache=True)
def _residual(ip, ix, dv, b, x, r):
    n = b.shape[0]
    if n < SERIAL_BELOW:
        for i in range(n):
            s = b[i]
            for k in range(ip[i], ip[i + 1]):
                s -= dv[k] * x[ix[k]]
            r[i] = s
    else:
        _residual_p(ip, ix, dv, b, x, r)


@nb.njit(cache=True)
def _level(lv, n, ip0, ix0, dv0, c_ip, c_ix, c_dv, c_po, c_eo):
    """CSR views of level lv: the current fine matrix for lv = 0, else packed coarse ones."""
    if lv == 0:
        return ip0, ix0, dv0
    k = lv - 1
    return c_ip[c_po[k]:c_po[k] + n + 1], c_ix[c_eo[k]:], c_dv[c_eo[k]:]


@nb.njit(cache=True)
def _vcycle(nlev, nsz, noff, ip0, ix0, dv0, c_ip, c_ix, c_dv, c_po, c_eo,
            p_ip, p_ix, p_dv, p_po, p_eo, r_ip, r_ix, r_dv, r_po, r_eo,
            dinv, cinv, omega, nu, rhs, z, xs, bs, ts):
    """z = M rhs (one V-cycle). xs, bs, ts: work vectors of total length sum(nsz)."""
    n0 = nsz[0]
    bs[:n0] = rhs
    for lv in range(nlev - 1):
        o = noff[lv]
        n = nsz[lv]
        ip, ix, dv = _level(lv, n, ip0, ix0, dv0, c_ip, c_ix, c_dv, c_po, c_eo)
        b = bs[o:o + n]
        x = xs[o:o + n]
        t = ts[o:o + n]
        _smooth(ip, ix, dv, dinv[o:o + n], omega if lv > 0 else OMEGA_FINE, nu, b, x, t,
                True)
        _residual(ip, ix, dv, b, x, t)
        oc = noff[lv + 1]
        nc = nsz[lv + 1]
        _spmv(r_ip[r_po[lv]:r_po[lv] + nc + 1], r_ix[r_eo[lv]:], r_dv[r_eo[lv]:], t,
              bs[oc:oc + nc])
    lv = nlev - 1
    o = noff[lv]
    n = nsz[lv]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += cinv[i, j] * bs[o + j]
        xs[o + i] = acc
    for lv in range(nlev - 2, -1, -1):
        o = noff[lv]
        n = nsz[lv]
        oc = noff[lv + 1]
        nc = nsz[lv + 1]
        t = ts[o:o + n]
        x = xs[o:o + n]
        _spmv(p_ip[p_po[lv]:p_po[lv] + n + 1], p_ix[p_eo[lv]:], p_dv[p_eo[lv]:],
              xs[oc:oc + nc], t)
        x += t
        ip, ix, dv = _level(lv, n, ip0, ix0, dv0, c_ip, c_ix, c_dv, c_po, c_eo)
        _smooth(ip, ix, dv, dinv[o:o + n], omega if lv > 0 else OMEGA_FINE, nu, bs[o:o + n],
                x, t, False)
    z[:] = xs[:n0]


@nb.njit(cache=True, parallel=True)
def _dot_p(a, b):
    s = 0.0
    for i in nb.prange(a.shape[0]):
        s += a[i] * b[i]
    return s


@nb.njit(cache=True)
def _dot(a, b):
    if a.shape[0] >= SERIAL_BELOW:
        return _dot_p(a, b)
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@nb.njit(cache=True, parallel=True)
def _axpy_cg_p(x, r, p, ap, alpha):
    for i in nb.prange(x.shape[0]):
        x[i] += alpha * p[i]
        r[i] -= alpha * ap[i]


@nb.njit(cache=True)
def _axpy_cg(x, r, p, ap, alpha):
    if x.shape[0] >= SERIAL_BELOW:
        _axpy_cg_p(x, r, p, ap, alpha)
        return
    for i in range(x.shape[0]):
        x[i] += alpha * p[i]
        r[i] -= alpha * ap[i]


@nb.njit(cache=True, parallel=True)
def _xpby_p(z, p, beta):
    for i in nb.prange(z.shape[0]):
        p[i] = z[i] + beta * p[i]


@nb.njit(cache=True)
def _xpby(z, p, beta):
    if z.shape[0] >= SERIAL_BELOW:
        _xpby_p(z, p, beta)
        return
    for i in range(z.shape[0]):
        p[i] = z[i] + beta * p[i]


@nb.njit(cache=True)
def _pcg(ip, ix, dv, b, x, tol, maxiter, nlev, nsz, noff,
         c_ip, c_ix, c_dv, c_po, c_eo, p_ip, p_ix, p_dv, p_po, p_eo,
         r_ip, r_ix, r_dv, r_po, r_eo, dinv, cinv, omega, nu):
    n = b.shape[0]
    tot = noff[nlev - 1] + nsz[nlev - 1]
    xs = np.zeros(tot)
    bs = np.zeros(tot)
    ts = np.zeros(tot)
    r = np.empty(n)
    _residual(ip, ix, dv, b, x, r)
    nb_ = np.sqrt(_dot(b, b))
    if nb_ == 0.0:
        return 0, 0.0
    z = np.empty(n)
    _vcycle(nlev, nsz, noff, ip, ix, dv, c_ip, c_ix, c_dv, c_po, c_eo, p_ip, p_ix, p_dv, p_po,
            p_eo, r_ip, r_ix, r_dv, r_po, r_eo, dinv, cinv, omega, nu, r, z, xs, bs, ts)
    p = z.copy()
    rz = _dot(r, z)
    ap = np.empty(n)
    it = 0
    res = np.sqrt(_dot(r, r)) / nb_
    while res > tol and it < maxiter:
        _spmv(ip, ix, dv, p, ap)
        pap = _dot(p, ap)
        if pap <= 0.0:
            break
        alpha = rz / pap
        _axpy_cg(x, r, p, ap, alpha)
        it += 1
        res = np.sqrt(_dot(r, r)) / nb_
        if res <= tol:
            break
        _vcycle(nlev, nsz, noff, ip, ix, dv, c_ip, c_ix, c_dv, c_po, c_eo, p_ip, p_ix, p_dv,
                p_po, p_eo, r_ip, r_ix, r_dv, r_po, r_eo, dinv, cinv, omega, nu, r, z, xs, bs,
                ts)
        rz_new = _dot(r, z)
        _xpby(z, p, rz_new / rz)
        rz = rz_new
    return it, res


def _pack(mats):
    """Flatten a list of CSR matrices, each as arrays (indptr, indices, data): (indptr,
    indices (uint32), data, ptr and entry offsets)."""
    if not mats:
        return (np.zeros(1, np.uint64), np.zeros(1, np.uint32), np.zeros(1),
                np.zeros(1, np.int64), np.zeros(1, np.int64))
    ip = np.concatenate([m[0].astype(np.uint64) for m in mats])
    ix = np.concatenate([m[1].astype(np.uint32) for m in mats])
    dv = np.concatenate([m[2].astype(np.float64) for m in mats])
    po = np.cumsum([0] + [m[0].size for m in mats[:-1]]).astype(np.int64)
    eo = np.cumsum([0] + [m[1].size for m in mats[:-1]]).astype(np.int64)
    return ip, ix, dv, po, eo


@nb.njit(cache=True)
def _diagonal(ip, ix, dv):
    """The diagonal of a square CSR matrix (duplicates summed, as scipy's diagonal())."""
    n = ip.shape[0] - 1
    d = np.zeros(n)
    for i in range(n):
        for e in range(ip[i], ip[i + 1]):
            if ix[e] == i:
                d[i] += dv[e]
    return d


def _replace_first_arrays(pack, ip0, ix0, dv0):
    """The :func:`_pack` ``pack`` with its first matrix replaced by the CSR arrays ``ip0``
    (uint64), ``ix0`` (uint32), ``dv0`` (the others' arrays are reused as they are)."""
    ip, ix, dv, po, eo = pack
    n_ip, n_nz = (int(po[1]), int(eo[1])) if po.size > 1 else (ip.size, ix.size)
    ip = np.concatenate([ip0, ip[n_ip:]])
    ix = np.concatenate([ix0, ix[n_nz:]])
    dv = np.concatenate([dv0, dv[n_nz:]])
    po = np.concatenate([[0], po[1:] - n_ip + ip0.size]).astype(np.int64)
    eo = np.concatenate([[0], eo[1:] - n_nz + ix0.size]).astype(np.int64)
    return ip, ix, dv, po, eo


@nb.njit(cache=True)
def _select_rows(ip, ix, dv, keep, added):
    """Rows ``keep`` (in that order; an entry -1 gives an empty row) of the first matrix of a
    pack (CSR arrays starting at offset 0), then ``added`` empty rows: (indptr, indices,
    data), entries in their order."""
    ip = ip.astype(np.int64)
    m = keep.shape[0]
    out_ip = np.empty(m + added + 1, np.int64)
    out_ip[0] = 0
    nnz = 0
    for r in range(m):
        i = keep[r]
        if i >= 0:
            nnz += ip[i + 1] - ip[i]
        out_ip[r + 1] = nnz
    for r in range(m, m + added):
        out_ip[r + 1] = nnz
    out_ix = np.empty(nnz, np.uint32)
    out_dv = np.empty(nnz)
    for r in range(m):
        i = keep[r]
        if i < 0:
            continue
        o = out_ip[r]
        for e in range(ip[i], ip[i + 1]):
            out_ix[o] = ix[e]
            out_dv[o] = dv[e]
            o += 1
    return out_ip.astype(np.uint64), out_ix, out_dv


@nb.njit(cache=True)
def _transpose(ip, ix, dv, ncol):
    """CSR of the transpose of CSR (ip, ix, dv) with ``ncol`` columns; each row's entries in
    increasing column order of the original (as scipy's conversion gives them)."""
    ip = ip.astype(np.int64)
    n = ip.shape[0] - 1
    nnz = ix.shape[0]
    out_ip = np.zeros(ncol + 1, np.int64)
    for e in range(nnz):
        out_ip[ix[e] + 1] += 1
    for c in range(ncol):
        out_ip[c + 1] += out_ip[c]
    fill = out_ip[:-1].copy()
    out_ix = np.empty(nnz, np.uint32)
    out_dv = np.empty(nnz)
    for i in range(n):
        for e in range(ip[i], ip[i + 1]):
            c = ix[e]
            o = fill[c]
            out_ix[o] = i
            out_dv[o] = dv[e]
            fill[c] = o + 1
    return out_ip.astype(np.uint64), out_ix, out_dv


def _coarse_inverse(A):
    """Dense (pseudo-)inverse of the coarsest level. Rows without off-diagonal entries
    (identity rows of walls and of water cut off from the rest, which Ruge-Stueben never
    coarsens away, so a mostly dry domain leaves thousands of them on the coarsest level) are
    inverted directly; the pseudo-inverse is taken of the coupled rest only."""
    A = sp.csr_matrix(A)
    d = A.diagonal()
    offdiag = np.diff(A.indptr) - (A.diagonal() != 0)
    cols = np.bincount(A.indices, minlength=A.shape[0]) - (d != 0)
    iso = (offdiag == 0) & (cols == 0) & (d != 0)
    inv = np.zeros(A.shape)
    k = np.nonzero(iso)[0]
    inv[k, k] = 1.0 / d[k]
    rest = np.nonzero(~iso)[0]
    if rest.size:
        inv[np.ix_(rest, rest)] = _spd_inverse(A[rest][:, rest].toarray())
    return inv


def _spd_inverse(a):
    """Inverse of a symmetric positive definite matrix by Cholesky (a few times faster than
    the SVD of a pseudo-inverse); the pseudo-inverse where it is singular or too ill-conditioned
    for Cholesky to be trusted (a closed sub-domain's pressure constant)."""
    try:
        c = scipy.linalg.cho_factor(a, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(a)
    d = np.abs(np.diag(c[0]))
    if d.min() <= 1e-7 * d.max():           # pivot ratio^2 ~ 1e-14: numerically singular
        return np.linalg.pinv(a)
    return scipy.linalg.cho_solve(c, np.eye(a.shape[0]), check_finite=False)


@nb.njit(cache=True, parallel=True)
def _pack_rows_p(indptr, rowlen, indices, data, nonfinite, off, ix, dv, diag):
    """CSR (uint64 row pointers ``off``, uint32 column indices ``ix``, values ``dv``, the
    first ``off[n]`` entries) and the diagonal ``diag`` (a row's first entry where it is the
    row's own column, else 0) from rows written at the start of their slots
    (:func:`sph.assemble_ppe`): the offsets, then a block copy per row on the threads; returns
    whether every entry is finite. The copy is written out here: through a helper taking
    the offset as an argument (inlined by numba or by LLVM) it took twice as long (jet twin,
    one thread: 225 against 115 us), and so did offsets read from the uint64 row pointers."""
    n = rowlen.shape[0]
    o = np.empty(n + 1, np.int64)
    o[0] = 0
    off[0] = 0
    bad = 0
    for i in range(n):
        o[i + 1] = o[i] + rowlen[i]
        off[i + 1] = o[i + 1]
        bad += nonfinite[i]
    for i in nb.prange(n):
        a = np.int64(indptr[i])
        b = o[i]
        m = rowlen[i]
        for k in range(m):
            ix[b + k] = indices[a + k]
            dv[b + k] = data[a + k]
        diag[i] = data[a] if m > 0 and indices[a] == i else 0.0
    return bad == 0


# the one-thread copy, for matrices below SERIAL_BELOW rows (the same arrays)
_pack_rows = serial_variant(_pack_rows_p)


# ---------------------------------------------------------------- Ruge-Stueben setup
# pyamg's classical Ruge-Stueben setup as ruge_stuben_solver(A, max_coarse=...) does it with its
# defaults (classical strength, theta 0.25, 'abs' norm; RS splitting without a second pass;
# modified classical interpolation; Galerkin coarse operators R A P, R = P^T), level by level,
# with pyamg's C++ kernels (amg_core) for the strength, the splitting and the interpolation
# and the glue between them in numba: the sparse bookkeeping that pyamg does through scipy
# objects (about half of a setup at the twins' 2,500 rows). The hierarchy is the same, entry
# by entry and in the same entry order (test_amg_setup.py compares it with pyamg's).

THETA = 0.25        # pyamg's default strength threshold (classical strength of connection)
MAX_LEVELS = 30     # pyamg's default


@nb.njit(cache=True)
def _strength_glue(n, ap, aj, ax, sp_, sj, sx):
    """From amg_core's classical strength (S pattern, a subsequence of each row of A, diagonal
    included): what pyamg makes of it, as three matrices on that pattern.
    (1) C: |S| scaled by the largest entry of its row, explicit zeros dropped
    (strength.classical_strength_of_connection); (2) its off-diagonal part sorted by column
    (split.RS's remove_diagonal, whose COO round trip sorts each row), with the transpose of
    that pattern; (3) for each entry of C, its position in A's row (the values that
    classical_interpolation copies from A). Returns (cp, cj, cx, ca, op, oj, tp, tj)."""
    nnz = sp_[n]
    cp = np.empty(n + 1, np.int32)
    cj = np.empty(nnz, np.int32)
    cx = np.empty(nnz)
    ca = np.empty(nnz, np.int64)
    m = 0
    cp[0] = 0
    for i in range(n):
        big = 0.0
        for e in range(sp_[i], sp_[i + 1]):
            v = abs(sx[e])
            if v > big:
                big = v
        scale = 1.0 / big if big != 0.0 else 0.0
        a = ap[i]
        for e in range(sp_[i], sp_[i + 1]):
            j = sj[e]
            while aj[a] != j:
                a += 1
            v = abs(sx[e]) * scale
            if v != 0.0:
                cj[m] = j
                cx[m] = v
                ca[m] = a
                m += 1
            a += 1
        cp[i + 1] = m
    cj = cj[:m]
    cx = cx[:m]
    ca = ca[:m]
    # off-diagonal part, each row sorted by column
    op = np.empty(n + 1, np.int32)
    oj = np.empty(m, np.int32)
    k = 0
    op[0] = 0
    for i in range(n):
        r0 = k
        for e in range(cp[i], cp[i + 1]):
            if cj[e] != i:
                oj[k] = cj[e]
                k += 1
        for a in range(r0 + 1, k):          # insertion sort: rows are short
            v = oj[a]
            b = a - 1
            while b >= r0 and oj[b] > v:
                oj[b + 1] = oj[b]
                b -= 1
            oj[b + 1] = v
        op[i + 1] = k
    oj = oj[:k]
    # transpose of the off-diagonal pattern (rows of the transpose in increasing column)
    tp = np.zeros(n + 1, np.int32)
    for e in range(k):
        tp[oj[e] + 1] += 1
    for i in range(n):
        tp[i + 1] += tp[i]
    fill = tp[:n].copy()
    tj = np.empty(k, np.int32)
    for i in range(n):
        for e in range(op[i], op[i + 1]):
            c = oj[e]
            tj[fill[c]] = i
            fill[c] += 1
    return cp, cj, cx, ca, op, oj, tp, tj


@nb.njit(cache=True)
def _interp_pattern(n, cp, cj, cx, ca, ax, canonical):
    """classical_interpolation's C.eliminate_zeros(); C.data[:] = 1; C = C.multiply(A): the
    entries of C that survived the removal of strong F-F connections, with A's values, in the
    order scipy's element-wise product gives them (row order when A's rows are sorted, the
    reverse of it otherwise)."""
    ip = np.empty(n + 1, np.int32)
    ij = np.empty(cj.shape[0], np.int32)
    iv = np.empty(cj.shape[0])
    m = 0
    ip[0] = 0
    for i in range(n):
        r0 = m
        for e in range(cp[i], cp[i + 1]):
            if cx[e] != 0.0 and ax[ca[e]] != 0.0:
                ij[m] = cj[e]
                iv[m] = ax[ca[e]]
                m += 1
        if not canonical:
            a = r0
            b = m - 1
            while a < b:
                t = ij[a]
                ij[a] = ij[b]
                ij[b] = t
                u = iv[a]
                iv[a] = iv[b]
                iv[b] = u
                a += 1
                b -= 1
        ip[i + 1] = m
    return ip, ij[:m], iv[:m]


@nb.njit(cache=True)
def _is_canonical(ap, aj):
    for i in range(ap.shape[0] - 1):
        for e in range(ap[i] + 1, ap[i + 1]):
            if aj[e] <= aj[e - 1]:
                return False
    return True


@nb.njit(cache=True)
def _matmat(ap, aj, ax, bp, bj, bx, ncol):
    """C = A B for CSR A, B (int32 indices): scipy's csr_matmat, the same sums in the same
    order, each row's columns in the reverse order of their first appearance, exact zeros
    dropped."""
    n = ap.shape[0] - 1
    nxt = np.full(ncol, -1, np.int64)
    sums = np.zeros(ncol)
    cnt = 0
    # an upper bound of the entries: every product term a distinct column
    for i in range(n):
        for e in range(ap[i], ap[i + 1]):
            j = aj[e]
            cnt += bp[j + 1] - bp[j]
    cp = np.empty(n + 1, np.int32)
    cj = np.empty(cnt, np.int32)
    cx = np.empty(cnt)
    m = 0
    cp[0] = 0
    for i in range(n):
        head = -2
        length = 0
        for e in range(ap[i], ap[i + 1]):
            j = aj[e]
            v = ax[e]
            for f in range(bp[j], bp[j + 1]):
                k = bj[f]
                sums[k] += v * bx[f]
                if nxt[k] == -1:
                    nxt[k] = head
                    head = k
                    length += 1
        for _ in range(length):
            if sums[head] != 0.0:
                cj[m] = head
                cx[m] = sums[head]
                m += 1
            t = head
            head = nxt[head]
            nxt[t] = -1
            sums[t] = 0.0
        cp[i + 1] = m
    return cp, cj[:m], cx[:m]


def rs_hierarchy(A, max_coarse):
    """The Ruge-Stueben hierarchy of CSR ``A`` as pyamg.ruge_stuben_solver(A,
    max_coarse=max_coarse) builds it with its defaults: (level matrices A_0..A_L,
    interpolations P_0..P_{L-1}, restrictions R_k = P_k^T), each as CSR arrays (indptr,
    indices, data) with int32 indices."""
    A = sp.csr_matrix(A)
    mats = [(A.indptr.astype(np.int32), A.indices.astype(np.int32),
             A.data.astype(np.float64), A.shape[0])]
    ps = []
    rs_ = []
    while len(mats) < MAX_LEVELS and mats[-1][3] > max_coarse:
        ap, aj, ax, n = mats[-1]
        sp_ = np.empty_like(ap)
        sj = np.empty_like(aj)
        sx = np.empty_like(ax)
        amg_core.classical_strength_of_connection_abs(n, THETA, ap, aj, ax, sp_, sj, sx)
        cp, cj, cx, ca, op, oj, tp, tj = _strength_glue(n, ap, aj, ax, sp_, sj, sx)
        splitting = np.empty(n, np.int32)
        influence = np.zeros(n, np.int32)
        amg_core.rs_cf_splitting(n, op, oj, tp, tj, influence, splitting)
        nc = int(splitting.sum())
        if nc == n or nc == 0:
            break
        amg_core.remove_strong_FF_connections(n, cp, cj, cx, splitting)
        ip, ij, iv = _interp_pattern(n, cp, cj, cx, ca, ax, _is_canonical(ap, aj))
        pp = np.empty_like(ap)
        amg_core.rs_classical_interpolation_pass1(n, ip, ij, splitting, pp)
        pj = np.empty(pp[-1], np.int32)
        px = np.empty(pp[-1])
        amg_core.rs_classical_interpolation_pass2(n, ap, aj, ax, ip, ij, iv, splitting, pp,
                                                  pj, px, True)
        # R = P^T (scipy's P.T.tocsr() gives the same order)
        rp, rj, rx = _transpose(pp, pj, px, nc)
        rp, rj = rp.astype(np.int32), rj.astype(np.int32)
        rap = _matmat(rp, rj, rx, ap, aj, ax, n)
        cp2, cj2, cx2 = _matmat(*rap, pp, pj, px, nc)
        ps.append((pp, pj, px))
        rs_.append((rp, rj, rx))
        mats.append((cp2, cj2, cx2, nc))
    return [m[:3] for m in mats], ps, rs_


class CSRArrays:
    """A square sparse matrix in the arrays the numba CG reads: CSR with uint64 row pointers
    ``indptr``, uint32 column indices ``indices``, values ``data`` (no explicit zeros), its
    ``diag``onal and ``finite`` (all entries finite). Built from the PPE assembly by
    :meth:`from_rows`, a block copy per row and no scipy overhead per step; :meth:`scipy` is
    the same matrix as scipy CSR (int32 indices), for the multigrid setup and the other
    methods."""

    def __init__(self, indptr, indices, data, diag, finite):
        self.indptr, self.indices, self.data = indptr, indices, data
        self.diag, self.finite = diag, bool(finite)
        n = diag.shape[0]
        self.shape = (n, n)
        self._csr = None

    @classmethod
    def from_rows(cls, indptr, rowlen, indices, data, nonfinite):
        """From rows written at the start of their slots, as :func:`sph.assemble_ppe` writes
        them (row i: ``rowlen[i]`` entries from ``indptr[i]``; ``nonfinite[i]`` of them not
        finite); on the threads from SERIAL_BELOW rows."""
        n = rowlen.shape[0]
        slots = indices.shape[0]
        off, ix, dv = np.empty(n + 1, np.uint64), np.empty(slots, np.uint32), np.empty(slots)
        diag = np.empty(n)
        pack = _pack_rows if n < SERIAL_BELOW else _pack_rows_p
        finite = pack(indptr, rowlen, indices, data, nonfinite, off, ix, dv, diag)
        m = int(off[n])
        return cls(off, ix[:m], dv[:m], diag, finite)

    @property
    def nnz(self):
        return int(self.indices.shape[0])

    def diagonal(self):
        return self.diag

    def copy(self):
        """An independent copy, as scipy CSR (what a caller that keeps the matrix needs)."""
        return self.scipy().copy()

    def scipy(self):
        """The matrix as ``scipy.sparse.csr_matrix`` with int32 indices (built once)."""
        if self._csr is None:
            self._csr = sp.csr_matrix((self.data, self.indices.astype(np.int32),
                                       self.indptr.astype(np.int32)), shape=self.shape)
        return self._csr


class AMGCG:
    """Setup once (pyamg RS hierarchy), then :meth:`solve` with the current finest matrix."""

    def __init__(self, A, omega=2.0 / 3.0, nu=1, max_coarse=300):
        if isinstance(A, CSRArrays):
            A = A.scipy()
        mats, ps, rs = rs_hierarchy(A, max_coarse)
        self.nlev = len(mats)
        self.omega = float(omega)
        self.nu = int(nu)
        self.nsz = np.array([m[0].shape[0] - 1 for m in mats], np.int64)
        self.noff = np.concatenate([[0], np.cumsum(self.nsz)[:-1]]).astype(np.int64)
        last = int(self.nsz[-1])
        self.cinv = np.ascontiguousarray(_coarse_inverse(
            sp.csr_matrix(mats[-1][::-1], shape=(last, last))))
        self.p_pack = _pack(ps)
        self.r_pack = _pack(rs)
        self.c_pack = _pack(mats[1:])
        self.dinv = np.zeros(int(self.nsz.sum()))
        for k in range(1, self.nlev):
            o = self.noff[k]
            self.dinv[o:o + self.nsz[k]] = 1.0 / _diagonal(*mats[k])

    def adapt(self, keep, added, like=None):
        """Follow a change of the particle set without a new setup: the finest level keeps the
        rows ``keep`` of the old one (in that order) and gains ``added`` new rows at the end.
        Interpolation loses the dropped rows; a new row copies the interpolation row of the
        old row ``like[k]`` (``like``: one old row per added row, the nearest old particle, -1
        for none) or is zero (reached by the Jacobi smoothing of the finest level alone). The
        coarse levels stay. The V-cycle stays symmetric positive definite, so CG still applies;
        it converges a little more slowly until the next setup (jet twin, where the nozzle
        adds a row of particles every few steps: 11.1 PPE iterations a step and 22 setups in
        300 steps with zero rows, 9.9 and 16 with copied ones). Works from the packed arrays
        alone (a hierarchy restored from a checkpoint adapts the same way). Returns False,
        changing nothing, when there is no coarse level to keep (the only level is the dense
        one)."""
        if self.nlev < 2:
            return False
        keep = np.ascontiguousarray(keep, np.int64)
        added = int(added)
        if like is not None and added:
            like = np.ascontiguousarray(like, np.int64)
            if like.shape != (added,):
                raise ValueError(f'like needs one old row per added row ({added}), '
                                 f'got {like.shape}')
            keep, added = np.concatenate([keep, like]), 0
        ip, ix, dv, po, eo = self.p_pack
        p0 = _select_rows(ip, ix, dv, keep, added)
        r0 = _transpose(*p0, int(self.nsz[1]))
        n_old = int(self.nsz[0])
        self.nsz = self.nsz.copy()
        self.nsz[0] = keep.size + added
        self.noff = np.concatenate([[0], np.cumsum(self.nsz)[:-1]]).astype(np.int64)
        self.dinv = np.concatenate([np.zeros(self.nsz[0]), self.dinv[n_old:]])
        self.p_pack = _replace_first_arrays(self.p_pack, *p0)
        self.r_pack = _replace_first_arrays(self.r_pack, *r0)
        return True

    def solve(self, A, b, x0, tol, maxiter):
        """Return ``(x, iterations, relative residual)`` for the current matrix A (same size
        as the one the hierarchy was built from)."""
        n = A.shape[0]
        if n != self.nsz[0]:
            raise ValueError(f'matrix size {n} differs from the hierarchy ({self.nsz[0]})')
        if isinstance(A, CSRArrays):
            ip, ix = A.indptr, A.indices
        else:
            ip, ix = A.indptr.astype(np.uint64), A.indices.astype(np.uint32)
        self.dinv[:n] = 1.0 / A.diagonal()
        x = np.array(x0, dtype=np.float64, copy=True)
        it, res = _pcg(ip, ix, A.data,
                       np.ascontiguousarray(b, dtype=np.float64), x, float(tol), int(maxiter),
                       self.nlev, self.nsz, self.noff, *self.c_pack, *self.p_pack,
                       *self.r_pack, self.dinv, self.cinv, self.omega, self.nu)
        return x, int(it), float(res)
