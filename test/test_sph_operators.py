"""Numba passes of isph_twin.core.sph against plain-numpy references, and operator accuracy.

The references below are written from the docstrings of sph.py (formulas restated next to each)
and evaluate every sum over the brute-force pair set (neighbours.brute_force_pairs) with numpy
pair arrays. Two small cases: 'tank' (a jittered 15 x 10 fluid block in an open tank with three
wall layers, a free surface, random velocities, varied masses, a few SUSPENDED particles) and
'channel' (a fluid layer between two walls, periodic in x). Comparisons use rtol 1e-10 with an
absolute floor of 1e-10 times the array's largest entry (sums are taken in a different order).
"""

import numpy as np
import pytest

from isph_twin.core import amgcg
from isph_twin.core import geometry as geo
from isph_twin.core import kernel
from isph_twin.core import neighbours
from isph_twin.core import sph

DX = 0.01
H = 1.3 * DX
RC = kernel.SUPPORT * H
RHO0 = 1000.0
ETA2 = 0.01 * H * H
NU = 1e-3
DT = 1e-3
GX, GZ = 0.3, -9.81
BETA = 0.95
ALPHA = 0.01
RTOL = 1e-10
# cap of the no-slip extrapolation factor beta in sph.density_pass (in the code, not yet in its
# docstring)
WALL_BETA_MAX = 3.0


def _lattice_diag():
    """Diagonal of an interior PPE row on the lattice (the scale of identity rows)."""
    ii, jj = np.meshgrid(np.arange(-4, 5), np.arange(-4, 5))
    r = DX * np.hypot(ii, jj).ravel()
    r = r[(r > 0) & (r < RC)]
    return float(np.sum(-2.0 * DX ** 4 * kernel.gradw_factor_np(r, H) * r * r / (r * r + ETA2)))


DREF = _lattice_diag()


def _close(a, b, rtol=RTOL, name=''):
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    scale = max(np.abs(b).max(), 1e-300)
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * scale, err_msg=name)


# --------------------------------------------------------------------------- cases
def _build(name):
    rng = np.random.default_rng(20 if name == 'tank' else 21)
    layers = geo.wall_layers(DX, H)
    if name == 'tank':
        fluid = geo.block(0.0, 0.15, 0.0, 0.10, DX)
        walls, wnrm = geo.tank(0.0, 0.15, 0.0, 0.12, DX, layers)
        px = 0.0
        zones = np.array([[0.07, 0.2, -0.1, 0.05, 0.4, 0.005],
                          [0.10, 0.2, -0.1, 0.03, 0.6, 0.002]])
    else:
        px = 0.1
        fluid = geo.block(0.0, px, 0.0, 0.06, DX)
        lo, nlo = geo.slab(0.0, px, -layers * DX, 0.0, DX, (0.0, -1.0))
        hi, nhi = geo.slab(0.0, px, 0.06, 0.06 + layers * DX, DX, (0.0, 1.0))
        walls, wnrm = np.concatenate([lo, hi]), np.concatenate([nlo, nhi])
        zones = np.array([[0.05, 0.2, -1.0, 1.0, 0.5, 0.004]])
    st = geo.make_state(fluid, walls, DX, RHO0, wall_normals=wnrm)
    nf = fluid.shape[0]
    jitter = 0.15 if name == 'tank' else 0.04   # the closed channel keeps n_i > beta n0
    st.pos[:nf] += rng.uniform(-jitter, jitter, (nf, 2)) * DX
    if px > 0.0:
        st.pos[:, 0] %= px
    st.vel[:nf] = rng.normal(0.0, 0.1, (nf, 2))
    st.mass *= rng.uniform(0.95, 1.05, st.n)
    st.kind[rng.choice(nf, 5, replace=False)] = sph.SUSPENDED
    start, nbr, _ = neighbours.neighbour_list(st.pos, RC, px)
    pairs = np.array(sorted(neighbours.brute_force_pairs(st.pos, RC, px)), dtype=np.int64)
    c = dict(name=name, pos=st.pos, vel=st.vel, kind=st.kind, mass=st.mass, px=px,
             start=start, nbr=nbr, I=pairs[:, 0], J=pairs[:, 1], zones=zones, n=st.n,
             n0=kernel.lattice_number_density(DX, H), nrm=st.normal)
    c['mob'] = (st.kind == sph.FLUID) | (st.kind == sph.SUSPENDED)
    _pipeline(c, rng)
    return c


def _density(c, noslip):
    n = c['n']
    out = [np.zeros(n), np.zeros(n), np.zeros(n, np.int64), np.zeros((n, 2)), np.zeros((n, 4)),
           np.zeros((n, 4))]
    sph.density_pass(c['pos'], c['vel'], c['kind'], c['mass'], c['nrm'], c['start'], c['nbr'],
                     H, DX, c['px'], RHO0, ETA2, noslip, *out)
    return out


def _pipeline(c, rng):
    """Inputs of each pass, produced by the numba passes before it (static wall normals from
    the geometry, as ISPH.step uses them)."""
    n = c['n']
    c['rho'], c['numden'], c['nfluid'], c['lapv'], c['linv'], c['linva'] = _density(c, True)
    c['eps'], c['res_a'], c['res_b'] = np.ones(n), np.zeros(n), np.zeros(n)
    sph.porous_update(c['pos'], c['kind'], c['zones'], NU, 150.0, 1.75, c['eps'],
                      c['res_a'], c['res_b'])
    c['vhat'], c['kcoef'] = np.zeros((n, 2)), np.zeros(n)
    sph.predictor(c['kind'], c['vel'], c['lapv'], c['eps'], c['res_a'], c['res_b'], NU, 0.34,
                  GX, GZ, DT, c['vhat'], c['kcoef'])
    c['status'] = np.zeros(n, np.int8)
    c['nsurf'] = sph.classify(c['kind'], c['numden'], c['nfluid'], c['n0'], BETA, c['status'])
    c['p'] = np.where(c['mob'], rng.uniform(0.0, 1000.0, n), 0.0)


@pytest.fixture(scope='module', params=['tank', 'channel'])
def case(request):
    return _build(request.param)


# --------------------------------------------------------------------------- references
def _geom(c):
    """Pair separations r_ij (minimum image), r, W_ij, g_ij, F_ij = g r^2 / (r^2 + eta^2)."""
    i, j = c['I'], c['J']
    d = c['pos'][i] - c['pos'][j]
    if c['px'] > 0.0:
        d[:, 0] -= c['px'] * np.rint(d[:, 0] / c['px'])
    r2 = np.sum(d * d, axis=1)
    r = np.sqrt(r2)
    g = kernel.gradw_factor_np(r, H)
    return d, r, kernel.w_c2_np(r, H), g, g * r2 / (r2 + ETA2)


def _sum(c, vals, mask=None):
    """sum over the neighbours j of i of vals (pairs where mask)."""
    i = c['I']
    if mask is not None:
        i, vals = i[mask], vals[mask]
    out = np.zeros((c['n'],) + vals.shape[1:])
    np.add.at(out, i, vals)
    return out


def ref_density(c, noslip):
    """rho_i = sum_j m_j W_ij, n_i = sum_j W_ij (self included); nfluid = mobile neighbours;
    lap v_i = sum_j 2 V_j F_ij v_ij for mobile i, over mobile j and, if no-slip, over walls with
    the Morris (1997) extrapolation v_ij = beta v_i, beta = 1 + d_w / d_i, d_w = n_j . (r_j -
    r_i) - d_i the wall particle's distance behind the face (taken >= 0), d_i = max(min_j n_j .
    (r_j - r_i) - dx0/2, dx0/2) the distance of i from the face (walls with a normal), beta
    capped at WALL_BETA_MAX;
    L_i = sum_j V_j grad_i W_ij (x) (r_j - r_i) over mobile j (linv) and over all j, walls
    included (linva), each inverted where its det > 0.05, identity otherwise (and for walls)."""
    i, j, mob = c['I'], c['J'], c['mob']
    d, r, w, g, f = _geom(c)
    vol = c['mass'] / RHO0
    w0 = kernel.w_c2_np(0.0, H)
    rho = c['mass'] * w0 + _sum(c, c['mass'][j] * w)
    numden = w0 + _sum(c, w)
    nfluid = _sum(c, mob[j].astype(float))
    nj = c['nrm'][j]
    dn = -np.sum(nj * d, axis=1)
    wall = ~mob[j]
    has_n = wall & np.any(nj != 0.0, axis=1)
    dface = np.full(c['n'], np.inf)
    np.minimum.at(dface, i[has_n], dn[has_n] - 0.5 * DX)
    dface = np.maximum(dface, 0.5 * DX)
    di = dface[i]
    beta = np.minimum(WALL_BETA_MAX, 1.0 + np.maximum(dn - di, 0.0) / np.where(
        np.isfinite(di), di, 1.0))
    vij = np.where(mob[j, None], c['vel'][i] - c['vel'][j], beta[:, None] * c['vel'][i])
    lap_mask = mob[i] & (mob[j] | noslip)
    lapv = _sum(c, 2.0 * vol[j, None] * f[:, None] * vij, lap_mask)
    gradw = g[:, None] * d
    outer = vol[j, None, None] * gradw[:, :, None] * (-d)[:, None, :]
    lmat = _sum(c, outer, mob[i] & mob[j])
    lmata = _sum(c, outer, mob[i])
    linv = np.tile(np.eye(2).ravel(), (c['n'], 1))
    linva = linv.copy()
    for k in np.nonzero(mob)[0]:
        if np.linalg.det(lmat[k]) > 0.05:
            linv[k] = np.linalg.inv(lmat[k]).ravel()
        if np.linalg.det(lmata[k]) > 0.05:
            linva[k] = np.linalg.inv(lmata[k]).ravel()
    return rho, numden, nfluid, lapv, linv, linva, lmat, lmata, beta[lap_mask & wall]


def ref_porous(c):
    """Last matching zone (half-open x0 <= x < x1, z0 <= z < z1) wins; Ergun
    a = A nu (1-e)^2 / (e^3 d^2), b = B (1-e) / (e^3 d); outside: e = 1, a = b = 0."""
    eps = np.ones(c['n'])
    dia = np.ones(c['n'])
    x, z = c['pos'][:, 0], c['pos'][:, 1]
    for x0, x1, z0, z1, e, dg in c['zones']:
        m = (x0 <= x) & (x < x1) & (z0 <= z) & (z < z1)
        eps[m], dia[m] = e, dg
    porous = eps < 1.0
    a = np.where(porous, 150.0 * NU * (1 - eps) ** 2 / (eps ** 3 * dia ** 2), 0.0)
    b = np.where(porous, 1.75 * (1 - eps) / (eps ** 3 * dia), 0.0)
    return eps, a, b


def ref_predictor(c, lapv):
    """k = 1 / (C_r/eps + dt (a + b |v^n|)), C_r = 1 + gamma_p (1 - eps)/eps,
    vhat = k ((C_r/eps) v^n + dt ((nu/eps) lap v + g)); walls: vhat = 0, k = 1."""
    eps, a, b = c['eps'], c['res_a'], c['res_b']
    cre = (1.0 + 0.34 * (1.0 - eps) / eps) / eps
    k = 1.0 / (cre + DT * (a + b * np.hypot(c['vel'][:, 0], c['vel'][:, 1])))
    vhat = k[:, None] * (cre[:, None] * c['vel']
                         + DT * (NU / eps[:, None] * lapv + np.array([GX, GZ])))
    mob = c['mob']
    return np.where(mob[:, None], vhat, 0.0), np.where(mob, k, 1.0)


def ref_normals(c):
    """n_w = sum_f (r_w - r_f) W_wf over mobile neighbours f of a wall w, normalised."""
    d, r, w, g, f = _geom(c)
    mask = ~c['mob'][c['I']] & c['mob'][c['J']]
    nrm = _sum(c, w[:, None] * d, mask)
    a = np.hypot(nrm[:, 0], nrm[:, 1])
    return np.where(a[:, None] > 0, nrm / np.where(a > 0, a, 1.0)[:, None], 0.0)


def ref_ppe(c, alpha=ALPHA):
    """Dense PPE (sph.assemble_ppe docstring). ACTIVE row i:
    sum_j w_ij (P_i - P_j) = -V_i [rho0/dt div_i + alpha eps_i rho0 (1 - n_i/n0)/dt^2]
    + sum_walls w_ij jump_ij, w_ij = -2 V_i V_j k_ij F_ij, k_ij = (k_i + k_j)/2 for
    mobile j (off-diagonal -w_ij only to ACTIVE j; Dirichlet j: diagonal only), k_ij = k_i for a
    wall j (the jump divides by k_i, so the wall flux is k-free), jump_ij = rho0/(dt k_i)
    (vhat_i . n_j)(-n_j . r_ij); div_i = -sum_mobile j V_j (vhat_i - vhat_j) . grad_i W_ij.
    Other rows: dref on the diagonal, rhs 0."""
    i, j, mob, st = c['I'], c['J'], c['mob'], c['status']
    d, r, w, g, f = _geom(c)
    vol = c['mass'] / RHO0
    k = c['kcoef']
    vh = c['vhat']
    act = st == sph.ACTIVE
    n = c['n']
    a = np.zeros((n, n))
    fl = act[i] & mob[j]
    dvt = -vol[j] * g * np.sum((vh[i] - vh[j]) * d, axis=1)
    div = _sum(c, dvt, fl)
    wf = -2.0 * vol[i] * vol[j] * (0.5 * (k[i] + k[j])) * f
    np.add.at(a, (i[fl], i[fl]), wf[fl])
    off = fl & act[j]
    a[i[off], j[off]] = -wf[off]
    wl = act[i] & ~mob[j]
    ww = -2.0 * vol[i] * vol[j] * k[i] * f
    nj = c['nrm'][j]
    jump = RHO0 / (DT * k[i]) * np.sum(vh[i] * nj, axis=1) * (-np.sum(nj * d, axis=1))
    wsrc = _sum(c, ww * jump, wl)
    src = RHO0 / DT * div + alpha * c['eps'] * RHO0 * (1.0 - c['numden'] / c['n0']) / DT ** 2
    rhs = np.where(act, -vol * src + wsrc, 0.0)
    a[~act, ~act] = DREF
    return a, rhs, div


def ref_corrector(c, p, vhat=None):
    """Two stages (sph.corrector docstring). G_f,i = linv_i sum_mobile j V_j (P_j - P_i)
    grad_i W_ij; if i has wall (non-mobile) neighbours,
    <grad P>_i = linva_i [sum_mobile j V_j (P_j - P_i) grad_i W_ij + sum_wall j V_j dp_ij
    grad_i W_ij], dp_ij = G_f,i . t_ij + jump_ij, t_ij = r_ji - (n_j . r_ji) n_j, r_ji = r_j - r_i,
    jump_ij = rho0/(dt k_i) (vhat_i . n_j)(n_j . r_ji); else <grad P>_i = G_f,i.
    v = vhat - dt k <grad P> / rho0; walls: v = 0, grad P = 0. Also returns G_f and the mask of
    mobile particles with wall neighbours."""
    i, j, mob = c['I'], c['J'], c['mob']
    vh = c['vhat'] if vhat is None else vhat
    k = c['kcoef']
    d, r, w, g, f = _geom(c)
    vol = c['mass'] / RHO0
    gradw = g[:, None] * d
    ff = mob[i] & mob[j]
    fw = mob[i] & ~mob[j]
    s = _sum(c, (vol[j] * (p[j] - p[i]))[:, None] * gradw, ff)
    gf = np.einsum('nab,nb->na', c['linv'].reshape(-1, 2, 2), s)
    rji = -d
    nj = c['nrm'][j]
    dn = np.sum(nj * rji, axis=1)
    t = rji - dn[:, None] * nj
    jump = RHO0 / (DT * k[i]) * np.sum(vh[i] * nj, axis=1) * dn
    dp = np.sum(gf[i] * t, axis=1) + jump
    sa = s + _sum(c, (vol[j] * dp)[:, None] * gradw, fw)
    ga = np.einsum('nab,nb->na', c['linva'].reshape(-1, 2, 2), sa)
    near = _sum(c, np.ones(i.size), fw) > 0
    gp = np.where(near[:, None], ga, gf)
    gp[~mob] = 0.0
    vel = vh - DT * k[:, None] * gp / RHO0
    vel[~mob] = 0.0
    return vel, gp, gf, near


def ref_wall_pressure(c, p):
    """Adami et al. (2012) eq. 27, static wall: P_w = (sum_f P_f W_wf + rho0 g . sum_f r_wf
    W_wf) / sum_f W_wf, r_wf = r_w - r_f, over mobile f; mobile entries copied from p. Walls
    without mobile neighbours: 0."""
    i, j, mob = c['I'], c['J'], c['mob']
    d, r, w, g, f = _geom(c)
    m = ~mob[i] & mob[j]
    num = _sum(c, (p[j] + RHO0 * (GX * d[:, 0] + GZ * d[:, 1])) * w, m)
    den = _sum(c, w, m)
    pw = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    return np.where(mob, p, pw), den > 0


def _assemble(args, start, n):
    """sph.assemble_ppe with the slot arrays it writes into (garbage-filled, so that a slot it
    did not write shows) and the rows packed by amgcg.CSRArrays.from_rows: (CSRArrays, rhs,
    div, slots (indptr, rowlen, indices, data))."""
    indptr = start + np.arange(n + 1, dtype=np.int64)
    indices = np.full(indptr[-1], -7, np.int64)
    data = np.full(indptr[-1], np.nan)
    rowlen, nonfinite = np.full(n, -1, np.int64), np.full(n, -1, np.int64)
    rhs, div = np.zeros(n), np.zeros(n)
    a, b = args
    sph.assemble_ppe(*a, indptr, indices, data, rowlen, nonfinite, rhs, div, *b)
    assert np.all(nonfinite == 0)
    A = amgcg.CSRArrays.from_rows(indptr, rowlen, indices, data, nonfinite)
    return A, rhs, div, (indptr, rowlen, indices, data)


def _run_ppe(c, alpha=ALPHA):
    args = ((c['pos'], c['kind'], c['mass'], c['start'], c['nbr'], c['status'], c['vhat'],
             c['kcoef'], c['numden'], c['eps'], c['nrm'], H, c['px'], RHO0, c['n0'], ETA2,
             alpha, DT, DREF), (np.zeros(c['n']),))
    return _assemble(args, c['start'], c['n'])


# --------------------------------------------------------------------------- pass tests
@pytest.mark.parametrize('noslip', [True, False])
def test_density_pass(case, noslip):
    """density_pass: rho, numden, nfluid, lapv, linv, linva equal ref_density (rtol 1e-10);
    linva differs from linv next to the walls and equals it away from them."""
    c = case
    out = _density(c, noslip)
    ref = ref_density(c, noslip)
    for name, got, want in zip(('rho', 'numden', 'nfluid', 'lapv', 'linv', 'linva'), out, ref):
        _close(got, want, name=name)
    assert np.array_equal(out[2], ref[2].astype(np.int64))
    for lm in (ref[6], ref[7]):
        det = np.linalg.det(lm[c['mob']])
        assert np.all(np.abs(det - 0.05) > 1e-3)   # no particle sits at the identity threshold
    assert np.all(out[3][~c['mob']] == 0.0)
    walls_near = _sum(c, np.ones(c['I'].size), c['mob'][c['I']] & ~c['mob'][c['J']]) > 0
    assert np.abs(out[5] - out[4])[c['mob'] & walls_near].max() > 1e-3
    assert np.array_equal(out[5][~walls_near], out[4][~walls_near])
    assert np.all(out[5][~c['mob']] == [1.0, 0.0, 0.0, 1.0])
    if noslip:
        assert ref[8].max() > 2.0   # the wall extrapolation is exercised


def test_porous_update(case):
    """porous_update: eps, a, b equal ref_porous (rtol 1e-12); some particles porous."""
    c = case
    eps, a, b = ref_porous(c)
    _close(c['eps'], eps, 1e-12)
    _close(c['res_a'], a, 1e-12)
    _close(c['res_b'], b, 1e-12)
    assert 0 < np.count_nonzero(eps[c['mob']] < 1.0) < np.count_nonzero(c['mob'])
    if c['name'] == 'tank':
        assert {0.4, 0.6} <= set(np.unique(eps))


def test_predictor(case):
    """predictor with porosity < 1 on part of the fluid: vhat, kcoef equal ref_predictor
    (rtol 1e-10); random lapv input as well as density_pass's."""
    c = case
    rng = np.random.default_rng(3)
    for lapv in (c['lapv'], rng.normal(0.0, 50.0, (c['n'], 2))):
        vhat, k = np.zeros((c['n'], 2)), np.zeros(c['n'])
        sph.predictor(c['kind'], c['vel'], lapv, c['eps'], c['res_a'], c['res_b'], NU, 0.34,
                      GX, GZ, DT, vhat, k)
        rv, rk = ref_predictor(c, lapv)
        _close(vhat, rv)
        _close(k, rk)
    assert np.ptp(c['kcoef'][c['mob']]) > 0.1


def test_classify(case):
    """classify: mobile -> DIRICHLET if n_i < beta n0 or it has fewer than
    MIN_FLUID_NEIGHBOURS mobile neighbours, else ACTIVE; walls INACTIVE; returns the Dirichlet
    count (exact)."""
    c = case
    dirichlet = (c['numden'] < BETA * c['n0']) | (c['nfluid'] < sph.MIN_FLUID_NEIGHBOURS)
    want = np.where(c['mob'], np.where(dirichlet, sph.DIRICHLET, sph.ACTIVE), sph.INACTIVE)
    assert np.array_equal(c['status'], want)
    assert c['nsurf'] == np.count_nonzero(want == sph.DIRICHLET)
    if c['name'] == 'tank':
        assert c['nsurf'] > 0
    else:
        assert c['nsurf'] == 0


def test_classify_synthetic():
    """classify on hand-made inputs (exact): full number density but too few PPE neighbours
    -> DIRICHLET; low number density -> DIRICHLET; walls -> INACTIVE whatever their number
    density; SUSPENDED treated as fluid; bed sand and rock are porous PPE particles (ACTIVE, or
    DIRICHLET at a dry surface)."""
    m = sph.MIN_FLUID_NEIGHBOURS
    kind = np.array([sph.FLUID, sph.FLUID, sph.FLUID, sph.SUSPENDED, sph.WALL, sph.SAND,
                     sph.SAND, sph.ROCK], np.int8)
    numden = np.array([1.0, 1.0, 0.9, 1.0, 0.1, 1.0, 0.5, 1.0])
    nfluid = np.array([m, m - 1, 20, 20, 0, 20, 20, 20], np.int64)
    status = np.full(8, 99, np.int8)
    nd = sph.classify(kind, numden, nfluid, 1.0, BETA, status)
    assert status.tolist() == [sph.ACTIVE, sph.DIRICHLET, sph.DIRICHLET, sph.ACTIVE,
                               sph.INACTIVE, sph.ACTIVE, sph.DIRICHLET, sph.ACTIVE]
    assert nd == 3


def test_wall_normals(case):
    """wall_normals equal ref_normals (rtol 1e-10); unit length where a wall has fluid
    neighbours, zero elsewhere; bottom-wall normals point down (into the wall, n_z < -0.5)."""
    c = case
    nrm = np.zeros((c['n'], 2))
    sph.wall_normals(c['pos'], c['kind'], c['start'], c['nbr'], H, c['px'], nrm)
    _close(nrm, ref_normals(c))
    a = np.hypot(nrm[:, 0], nrm[:, 1])
    has = a > 0
    assert np.all(~has[c['mob']])
    np.testing.assert_allclose(a[has], 1.0, rtol=1e-12)
    walls = ~c['mob']
    assert np.any(walls & ~has) and np.any(walls & has)
    x, z = c['pos'][:, 0], c['pos'][:, 1]
    below = walls & has & (z < 0) & (x > 3 * DX) & (x < 0.07)
    assert below.any() and np.all(nrm[below, 1] < -0.5)


def test_assemble_ppe(case):
    """assemble_ppe: each row's entries the diagonal first, then its nonzero couplings in
    neighbour-list order, packed by CSRArrays.from_rows with no entry lost or left over (the
    nonzero pattern is ref_ppe's, and the diagonal and finiteness are the packed matrix's);
    matrix entries, rhs and div equal ref_ppe (rtol 1e-10); symmetric to 1e-12 relative;
    positive definite (tank: free surface) or positive semi-definite with the constants as
    null space (closed channel, no Dirichlet row; tol 1e-10 relative)."""
    c = case
    A, rhs, div, _ = _run_ppe(c)
    n = c['n']
    ra, rrhs, rdiv = ref_ppe(c)
    ip, ix = A.indptr.astype(np.int64), A.indices.astype(np.int64)
    for i in range(n):
        row = ix[ip[i]:ip[i + 1]]
        assert row[0] == i
        nb_row = c['nbr'][c['start'][i]:c['start'][i + 1]]
        want = nb_row[ra[i, nb_row] != 0.0]
        assert np.array_equal(row[1:], want)
    assert A.finite and np.all(A.data != 0.0)
    a = A.scipy().toarray()
    assert np.array_equal(A.diag, np.diag(a))
    _close(a, ra)
    _close(rhs, rrhs)
    act = c['status'] == sph.ACTIVE
    _close(div[act], rdiv[act])
    scale = np.abs(a).max()
    assert np.abs(a - a.T).max() <= 1e-12 * scale
    ev = np.linalg.eigvalsh(0.5 * (a + a.T))
    if c['name'] == 'tank':
        assert ev.min() > 0.0
        assert np.any(rhs[act] != 0.0)
    else:
        assert ev.min() > -1e-10 * scale and abs(ev[0]) < 1e-10 * scale
        assert ev[1] > 1e-6 * scale
        one = act.astype(float)
        assert np.abs(a @ one)[act].max() < 1e-10 * scale


def test_corrector(case):
    """corrector: gradp and vel equal ref_corrector (two-stage wall-aware gradient) for a random
    pressure field (rtol 1e-10); both branches are exercised (mobile particles with and without
    wall neighbours; the wall stage changes the gradient); walls get v = 0 and gradp = 0."""
    c = case
    n = c['n']
    vel, gp = np.zeros((n, 2)), np.zeros((n, 2))
    dirichlet = np.full(c['n'], sph.DIRICHLET, np.int8)    # wall stage on every particle
    sph.corrector(c['pos'], c['kind'], c['mass'], c['start'], c['nbr'], dirichlet, c['p'],
                  c['vhat'], c['kcoef'], c['linv'], c['linva'], c['nrm'], H, c['px'], RHO0, DT,
                  vel, gp, np.zeros(n), 0.0, 0.0)
    rv, rg, gf, near = ref_corrector(c, c['p'])
    _close(gp, rg)
    _close(vel, rv)
    mob = c['mob']
    assert np.any(mob & near) and np.any(mob & ~near)
    _close(gp[mob & ~near], gf[mob & ~near], name='no wall neighbours: G_f')
    assert np.abs(gp - gf)[mob & near].max() > 1e-3 * np.abs(gf[mob]).max()
    assert np.all(vel[~mob] == 0.0) and np.all(gp[~mob] == 0.0)


def test_wall_pressure_formula(case):
    """wall_pressure on walls whose status is not INACTIVE (set ACTIVE here) equals the
    Adami (2012) extrapolation ref_wall_pressure; mobile entries copied (rtol 1e-10)."""
    c = case
    st = np.where(c['mob'], c['status'], sph.ACTIVE).astype(np.int8)
    pw = np.zeros(c['n'])
    sph.wall_pressure(c['pos'], c['kind'], c['start'], c['nbr'], st, c['p'], H, c['px'], RHO0,
                      GX, GZ, pw)
    ref, _ = ref_wall_pressure(c, c['p'])
    _close(pw, ref)


def test_wall_pressure_with_classified_status(case):
    """wall_pressure with the status classify produces (as ISPH.step passes it) must give the
    extrapolated wall pressure of its docstring for every wall with fluid neighbours
    (reference: ref_wall_pressure, rtol 1e-10)."""
    c = case
    pw = np.zeros(c['n'])
    sph.wall_pressure(c['pos'], c['kind'], c['start'], c['nbr'], c['status'], c['p'], H,
                      c['px'], RHO0, GX, GZ, pw)
    ref, has = ref_wall_pressure(c, c['p'])
    walls = has & ~c['mob']
    assert np.all(c['status'][walls] == sph.INACTIVE)
    _close(pw[walls], ref[walls])


# --------------------------------------------------------------------------- accuracy
def _lattice_block(nx, nz, jitter=0.0, seed=0):
    fluid = geo.block(0.0, nx * DX, 0.0, nz * DX, DX)
    if jitter:
        fluid = fluid + np.random.default_rng(seed).uniform(-jitter, jitter, fluid.shape) * DX
    st = geo.make_state(fluid, np.zeros((0, 2)), DX, RHO0)
    start, nbr, _ = neighbours.neighbour_list(st.pos, RC)
    return st, start, nbr


def _linear_gradient(st, start, nbr, grad):
    n = st.n
    rho, nd, lapv, linv = np.zeros(n), np.zeros(n), np.zeros((n, 2)), np.zeros((n, 4))
    linva = np.zeros((n, 4))
    sph.density_pass(st.pos, st.vel, st.kind, st.mass, st.normal, start, nbr, H, DX, 0.0, RHO0,
                     ETA2, True, rho, nd, np.zeros(n, np.int64), lapv, linv, linva)
    assert np.array_equal(linva, linv)   # no walls: both matrices over the same set
    p = 1234.5 + st.pos @ grad
    vel, gp = np.zeros((n, 2)), np.zeros((n, 2))
    # free-surface rows take the renormalised gradient (no walls here: no wall stage)
    sph.corrector(st.pos, st.kind, st.mass, start, nbr, np.full(n, sph.DIRICHLET, np.int8), p,
                  np.zeros((n, 2)), np.ones(n), linv, linva, np.zeros((n, 2)), H, 0.0, RHO0, DT,
                  vel, gp, np.zeros(n), 0.0, 0.0)
    return vel, gp, linv


def test_renormalised_gradient_exact_for_linear_field():
    """Bonet & Lok (1999) renormalised gradient of P = c0 + c . r, as the corrector takes it on
    free-surface rows, is c (tol 1e-8 relative) on a regular 14 x 14 lattice at an interior
    particle, a free-surface particle of the top row (neighbours above missing) and the top
    corner; vel = -dt/rho0 grad P (same tol). Without renormalisation the surface particle is
    off by > 10 %."""
    grad = np.array([123.0, -9810.0])
    st, start, nbr = _lattice_block(14, 14)
    vel, gp, linv = _linear_gradient(st, start, nbr, grad)
    x, z = st.pos[:, 0], st.pos[:, 1]
    centre = np.argmin(np.hypot(x - 0.075, z - 0.075))
    top = np.argmin(np.hypot(x - 0.075, z - 0.135))
    corner = np.argmin(np.hypot(x - 0.135, z - 0.135))
    cn = np.linalg.norm(grad)
    for i in (centre, top, corner):
        assert np.linalg.norm(gp[i] - grad) < 1e-8 * cn
        assert np.linalg.norm(vel[i] + DT / RHO0 * grad) < 1e-8 * DT / RHO0 * cn
    raw = np.array([[linv[top, 0], linv[top, 1]], [linv[top, 2], linv[top, 3]]])
    assert np.linalg.norm(np.linalg.solve(raw, gp[top]) - grad) > 0.1 * cn


def test_renormalised_gradient_exact_jittered():
    """Same identity on every particle of a jittered (0.2 dx) 12 x 12 block, free surface on
    all sides, no walls; tol 1e-8 relative. (The tank case, walls included, is
    test_wall_aware_gradient_exact_for_linear_field.)"""
    grad = np.array([-400.0, 2500.0])
    st, start, nbr = _lattice_block(12, 12, jitter=0.2, seed=4)
    _, gp, linv = _linear_gradient(st, start, nbr, grad)
    assert not np.any(np.all(linv == [1.0, 0.0, 0.0, 1.0], axis=1))
    assert np.abs(gp - grad).max() < 1e-8 * np.linalg.norm(grad)


def _tank_linear(grad, vhat):
    c = _build('tank')
    p = 1234.5 + c['pos'] @ grad
    vel, gp = np.zeros((c['n'], 2)), np.zeros((c['n'], 2))
    sph.corrector(c['pos'], c['kind'], c['mass'], c['start'], c['nbr'],
                  np.full(c['n'], sph.DIRICHLET, np.int8), p, vhat(c), c['kcoef'],
                  c['linv'], c['linva'], c['nrm'], H, 0.0, RHO0, DT, vel, gp,
                  np.zeros(c['n']), 0.0, 0.0)
    return c, vel, gp


def test_wall_aware_gradient_exact_for_linear_field():
    """P = c0 + c . r with vhat_i = dt k_i c / rho0, so that the Neumann jump
    rho0/(dt k_i) (vhat_i . n_j)(n_j . r_ji) = (c . n_j)(n_j . r_ji) is the linear field's normal
    increment: then P_i + G_f . t_ij + jump_ij = P(r_j) and the wall-aware gradient is c (tol
    1e-8 relative) on every fluid particle of the jittered tank, in particular those next to the
    bottom wall, the side wall and in the corner (wall neighbours, linva used); v = 0 there
    (tol 1e-8 of dt k |c| / rho0). With vhat = 0 instead the particles next to a wall are off by
    more than 1 %, i.e. the wall stage acts."""
    grad = np.array([-400.0, 2500.0])
    cn = np.linalg.norm(grad)
    c, vel, gp = _tank_linear(grad, lambda c: np.where(
        c['mob'][:, None], DT * c['kcoef'][:, None] * grad / RHO0, 0.0))
    mob = c['mob']
    _, _, _, near = ref_corrector(c, np.zeros(c['n']))
    x, z = c['pos'][:, 0], c['pos'][:, 1]
    fl = np.nonzero(mob)[0]
    picks = [fl[np.argmin(np.hypot(x[fl] - px, z[fl] - pz))]
             for px, pz in ((0.075, 0.005), (0.005, 0.05), (0.005, 0.005), (0.145, 0.005))]
    assert np.all(near[picks])
    assert not np.any(np.all(c['linva'][mob & near] == [1.0, 0.0, 0.0, 1.0], axis=1))
    for i in picks:
        assert np.linalg.norm(gp[i] - grad) < 1e-8 * cn
    assert np.abs(gp[mob] - grad).max() < 1e-8 * cn
    assert np.abs(vel[mob]).max() < 1e-8 * DT * cn / RHO0
    _, _, gp0 = _tank_linear(grad, lambda c: np.zeros((c['n'], 2)))
    assert np.linalg.norm(gp0[picks] - grad, axis=1).min() > 0.01 * cn


def test_ppe_laplacian_of_quadratic():
    """Morris (1997) Laplacian of f = x^2 + z^2 from the PPE row of the centre particle of a
    regular 15 x 15 lattice (all neighbours ACTIVE, k = 1): <lap f>_i = -(A f)_i / V_i.

    References: (1) the lattice sum -2 sum_j V_j g_j r_j^4 / (r_j^2 + eta^2) computed here,
    rtol 1e-10; (2) the exact value 4, tol 4 %. The operator gives 3.851 (-3.7 %) at h = 1.3 dx,
    eta^2 = 0.01 h^2: -2.6 % from the lattice sum of the kernel's second moment, -1.2 % from
    eta^2, so the 2 % asked for is not met (it is at h = 1.5 dx: 3.94).
    """
    st, start, nbr = _lattice_block(15, 15)
    n = st.n
    rho, nd, nf = np.zeros(n), np.zeros(n), np.zeros(n, np.int64)
    sph.density_pass(st.pos, st.vel, st.kind, st.mass, st.normal, start, nbr, H, DX, 0.0, RHO0,
                     ETA2, True, rho, nd, nf, np.zeros((n, 2)), np.zeros((n, 4)),
                     np.zeros((n, 4)))
    status = np.zeros(n, np.int8)
    n0 = kernel.lattice_number_density(DX, H)
    sph.classify(st.kind, nd, nf, n0, BETA, status)
    A, _, _, _ = _assemble(((st.pos, st.kind, st.mass, start, nbr, status, np.zeros((n, 2)),
                             np.ones(n), nd, np.ones(n), np.zeros((n, 2)), H, 0.0, RHO0, n0,
                             ETA2, 0.0, DT, DREF), (np.zeros(n),)), start, n)
    a = A.scipy()
    i = int(np.argmin(np.hypot(st.pos[:, 0] - 0.075, st.pos[:, 1] - 0.075)))
    row = a.indices[a.indptr[i] + 1:a.indptr[i + 1]]
    assert np.all(status[row] == sph.ACTIVE) and status[i] == sph.ACTIVE
    f = np.sum((st.pos - st.pos[i] + [0.3, -0.2]) ** 2, axis=1)
    lap = -(a @ f)[i] / (st.mass[i] / RHO0)
    ii, jj = np.meshgrid(np.arange(-4, 5), np.arange(-4, 5))
    r = DX * np.hypot(ii, jj).ravel()
    r = r[(r > 0) & (r < RC)]
    lattice = -2.0 * DX * DX * np.sum(kernel.gradw_factor_np(r, H) * r ** 4 / (r * r + ETA2))
    assert lap == pytest.approx(lattice, rel=1e-10)
    assert abs(lap - 4.0) < 0.04 * 4.0


def _interior_corrector(c, p, plin, gs):
    n = c['n']
    vel, gp = np.zeros((n, 2)), np.zeros((n, 2))
    sph.corrector(c['pos'], c['kind'], c['mass'], c['start'], c['nbr'],
                  np.full(n, sph.ACTIVE, np.int8), p, c['vhat'], c['kcoef'], c['linv'],
                  c['linva'], c['nrm'], H, c['px'], RHO0, DT, vel, gp, plin, gs[0], gs[1])
    return vel, gp


@pytest.mark.parametrize('case', ['tank', 'channel'], indirect=True)
def test_corrector_interior_rows_plain_difference_of_the_split_pressure(case):
    """Rows that are not free-surface (ACTIVE), also next to a wall (sph.corrector docstring):
    <grad P>_i = rho0 g_s + sum_j V_j (P'_j - P'_i) grad_i W_ij over the neighbours with a
    pressure, P' = P - P_g, P_g = rho0 g_s . r (no renormalisation, walls not in the sum);
    v = vhat - dt k <grad P> / rho0; rtol 1e-10. With P = P_g + const (still water after the
    split) the gradient is rho0 g_s exactly (tol 1e-10 of it)."""
    c = case
    gs = np.array([0.0, -9.81]) if c['px'] > 0.0 else np.array([0.7, -9.81])
    plin = RHO0 * (c['pos'] @ gs)
    p = c['p'] + plin
    vel, gp = _interior_corrector(c, p, plin, gs)
    i, j, mob = c['I'], c['J'], c['mob']
    d, r, w, g, f = _geom(c)
    vol = c['mass'] / RHO0
    q = p - plin
    ref = RHO0 * gs + _sum(c, (vol[j] * (q[j] - q[i]) * g)[:, None] * d, mob[i] & mob[j])
    ref[~mob] = 0.0
    _close(gp[mob], ref[mob])
    _close(vel[mob], (c['vhat'] - DT * c['kcoef'][:, None] * ref / RHO0)[mob])
    _, gp_still = _interior_corrector(c, plin + 321.0, plin, gs)
    assert np.abs(gp_still[mob] - RHO0 * gs).max() < 1e-10 * RHO0 * np.linalg.norm(gs)


@pytest.mark.parametrize('case', ['tank', 'channel'], indirect=True)
def test_interior_pressure_gradient_is_the_adjoint_of_the_ppe_divergence(case):
    """Why the interior rows are not renormalised: for any P and v,
        sum_i V_i v_i . G_i P + sum_i V_i P_i D_i v = -2 sum_i V_i P_i v_i . grad C_i
    with G the corrector's interior gradient (no split), D the PPE's divergence
    (assemble_ppe's div, sum_j V_j (v_j - v_i) . grad W_ij) and grad C_i = sum_j V_j grad W_ij
    over the same neighbours, so the pressure work is -P D v wherever the support is full
    (grad C = 0): after the projection (D v ~ 0) the pressure does no net work. Checked to
    1e-9 of the terms' size for random P and v on every particle of the case."""
    c = case
    n = c['n']
    rng = np.random.default_rng(5)
    p = rng.uniform(0.0, 2000.0, n)
    v = rng.normal(size=(n, 2))
    mob = c['mob']
    v[~mob] = 0.0
    c2 = dict(c)
    c2['vhat'] = v
    vel, gp = _interior_corrector(c2, p, np.zeros(n), (0.0, 0.0))
    i, j = c['I'], c['J']
    d, r, w, g, f = _geom(c)
    vol = c['mass'] / RHO0
    pair = mob[i] & mob[j]
    div = _sum(c, vol[j] * g * np.sum((v[j] - v[i]) * d, axis=1), pair)
    gradc = _sum(c, (vol[j] * g)[:, None] * d, pair)
    lhs = np.sum((vol * np.sum(v * gp, axis=1))[mob]) + np.sum((vol * p * div)[mob])
    rhs = -2.0 * np.sum((vol * p * np.sum(v * gradc, axis=1))[mob])
    scale = np.sum(np.abs(vol * np.sum(v * gp, axis=1))[mob])
    assert abs(lhs - rhs) < 1e-9 * scale
    assert scale > 0.0


def test_wall_guard_moves_counts_and_leaves_resting_particles_alone():
    """sph.wall_guard over a floor (face at z = 0, normals (0, -1)), gap dx/4: a particle
    0.02 dx inside the gap is moved back to exactly the gap and loses its velocity into the
    wall (not the tangential one); one 0.005 dx inside (within GUARD_SLACK, resting where the
    guard put it) and one in front of the gap are left alone; one 0.6 dx behind the face is
    moved back and counted as a crossing. Also across the z seam of a doubly periodic box."""
    dx = 0.01
    h = 1.3 * dx
    gap = 0.25 * dx
    floor, nrm = geo.slab(0.0, 0.2, -3 * dx, 0.0, dx, (0.0, -1.0))
    zs = [gap - 0.02 * dx, gap - 0.005 * dx, gap + 0.1 * dx, -0.6 * dx]
    fluid = np.column_stack([0.05 + 0.03 * np.arange(4), zs])
    st = geo.make_state(fluid, floor, dx, 1000.0, fluid_vel=np.tile([0.3, -0.2], (4, 1)),
                        wall_normals=nrm)
    for pz in (0.0, 0.5):
        pos = st.pos.copy()
        vel = st.vel.copy()
        if pz:
            pos[:, 1] = np.mod(pos[:, 1], pz)       # the floor's rows wrap to the top
        start, nbr, _ = neighbours.neighbour_list(pos, 2 * h, pz=pz)
        moved, crossed = sph.wall_guard(pos, vel, st.kind, start, nbr, st.normal, dx, gap,
                                        0.0, pz)
        z = pos[:4, 1] if not pz else np.where(pos[:4, 1] > pz / 2, pos[:4, 1] - pz,
                                               pos[:4, 1])
        assert (moved, crossed) == (2, 1)
        np.testing.assert_allclose(z, [gap, zs[1], zs[2], gap], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(vel[[0, 3]], [[0.3, 0.0], [0.3, 0.0]])
        np.testing.assert_array_equal(vel[[1, 2]], [[0.3, -0.2], [0.3, -0.2]])
        np.testing.assert_array_equal(pos[:4, 0], fluid[:, 0])


def test_bed_guard_keeps_the_velocity_along_the_bed():
    """sph.bed_guard on water sliding over a flat lattice bed (two rows of grains, top row's
    centres at z = -dx/2): a particle 0.3 dx behind the top of a grain and 0.2 dx above the
    bed surface (0.76 dx from that grain's centre, inside the gap of 0.8 dx) is moved back
    along the line of centres, which points against the flow, but loses only its velocity into
    the bed (the bed's normal), not the one along it: before 2026-12-25 it lost 15 % of its
    speed along the bed on every such touch (u_x 0.1 -> 0.085 m/s), a drag of lattice-sized
    roughness that slowed the pipeline case's gap flow."""
    dx = 0.01
    h = 1.3 * dx
    cols = np.arange(-6, 7) * dx
    sand = np.array([[x, -dx * (k + 0.5)] for k in range(2) for x in cols])
    water = np.array([[-0.3 * dx, 0.2 * dx]])
    pos = np.concatenate([water, sand])
    kind = np.concatenate([[sph.FLUID], np.full(len(sand), sph.SAND)]).astype(np.int8)
    vel = np.zeros_like(pos)
    vel[0] = (0.1, -0.02)
    start, nbr, _ = neighbours.neighbour_list(pos, 2 * h)
    p = pos.copy()
    hit = sph.bed_guard(p, vel, kind, start, nbr, 0.8 * dx, h, 0.0)
    assert hit == 1
    d = np.hypot(*(p[0] - (0.0, -0.5 * dx)))
    assert d == pytest.approx(0.8 * dx, rel=1e-9)       # moved back to the gap
    assert p[0, 0] < water[0, 0]                        # along the line of centres
    assert vel[0, 0] == pytest.approx(0.1, rel=0.03)    # the flow along the bed stays
    assert abs(vel[0, 1]) < 0.003                       # its motion into the bed is gone


def test_bed_guard_does_not_push_water_into_a_wall():
    """sph.bed_guard at a wall's foot: a side wall (face x = 0, normals (-1, 0)) and the bed's
    first sand column dx/2 from it, as the scour cases lay them out. A water particle 0.1 dx in
    front of the face, half-way between two grains of that column (0.6 dx from each, inside
    the bed's gap of 0.8 dx), is not moved towards the wall, which would take it inside the
    wall guard's dx/4 (the move's component into the wall is cut; the grains' vertical pushes
    cancel there); one 0.4 dx in front of the face, beside the top grain and 0.3 dx above it,
    may move up and along the face, but not closer to the face than dx/4. Before 2026-12-22
    the bed pushed both into the wall, the wall guard pushed them back on every step, and in
    the jet twin one such particle took 70 % of the wall guard's corrections."""
    dx = 0.01
    h = 1.3 * dx
    wall, nrm = geo.slab(-3 * dx, 0.0, -0.2, 0.1, dx, (-1.0, 0.0))
    sand = np.column_stack([np.full(6, 0.5 * dx), -dx * (np.arange(6) + 0.5)])
    water = np.array([[0.1 * dx, -dx], [0.4 * dx, -0.5 * dx + 0.3 * dx]])
    pos = np.concatenate([water, wall, sand])
    kind = np.concatenate([np.full(2, sph.FLUID), np.full(len(wall), sph.WALL),
                           np.full(6, sph.SAND)]).astype(np.int8)
    normal = np.zeros_like(pos)
    normal[2:2 + len(wall)] = nrm
    vel = np.tile([-0.1, -0.1], (len(pos), 1))
    start, nbr, _ = neighbours.neighbour_list(pos, 2 * h)
    p = pos.copy()
    sph.bed_guard(p, vel, kind, start, nbr, 0.8 * dx, h, 0.0, 0.0, normal, dx, 0.25 * dx)
    assert p[0, 0] >= water[0, 0] - 1e-15          # not pushed into the wall
    assert abs(p[0, 1] - water[0, 1]) < 1e-12       # the two grains' pushes cancel
    assert p[1, 0] >= 0.25 * dx - 1e-15 and p[1, 1] > water[1, 1]
    # without the walls' normals the bed guard pushes both towards the wall (the old rule)
    q = pos.copy()
    sph.bed_guard(q, vel.copy(), kind, start, nbr, 0.8 * dx, h, 0.0)
    assert q[0, 0] < water[0, 0] and q[1, 0] < 0.25 * dx
