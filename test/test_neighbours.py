"""Cell-linked-list neighbour search (isph_twin.core.neighbours) against brute force.

Reference: neighbours.brute_force_pairs (numpy O(N^2)) and, for large N, scipy's cKDTree.
Pair sets must agree exactly (no tolerance): every test compares sets of ordered pairs.
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from isph_twin.core import neighbours


def _pairs(start, nbr):
    """Set of ordered pairs (i, j) of a CSR neighbour list."""
    rows = np.repeat(np.arange(start.size - 1), np.diff(start))
    return set(zip(rows.tolist(), nbr.tolist()))


def _check_csr(start, nbr, pos, rc, px=0.0):
    """CSR structure and row-by-row equality with brute force (exact)."""
    n = pos.shape[0]
    assert start.shape == (n + 1,)
    assert start[0] == 0 and start[-1] == nbr.size
    assert np.all(np.diff(start) >= 0)
    assert nbr.size == 0 or (nbr.min() >= 0 and nbr.max() < n)
    ref = neighbours.brute_force_pairs(pos, rc, px)
    rows = [set() for _ in range(n)]
    for i, j in ref:
        rows[i].add(j)
    for i in range(n):
        row = nbr[start[i]:start[i + 1]].tolist()
        assert i not in row, f'self pair in row {i}'
        assert len(row) == len(set(row)), f'duplicate entry in row {i}'
        assert set(row) == rows[i], f'row {i} differs from brute force'
    assert _pairs(start, nbr) == ref
    return ref


def _lattice(nx, nz, dx):
    gx, gz = np.meshgrid(np.arange(nx) * dx, np.arange(nz) * dx, indexing='ij')
    return np.column_stack([gx.ravel(), gz.ravel()])


def test_random_positions():
    """N = 600 uniform random points (seeded), rc giving ~20 neighbours; exact vs brute force."""
    rng = np.random.default_rng(10)
    pos = rng.uniform([-0.3, 0.1], [0.7, 0.7], (600, 2))
    rc = 0.06
    start, nbr, cell_of = neighbours.neighbour_list(pos, rc)
    ref = _check_csr(start, nbr, pos, rc)
    assert 10 < len(ref) / 600 < 40
    assert cell_of.shape == (600,)


def test_jittered_lattice():
    """Lattice 25 x 20, dx = 0.01, jitter 0.2 dx, rc = 2.6 dx; exact vs brute force."""
    rng = np.random.default_rng(11)
    dx = 0.01
    pos = _lattice(25, 20, dx) + rng.uniform(-0.2, 0.2, (500, 2)) * dx
    start, nbr, _ = neighbours.neighbour_list(pos, 2.6 * dx)
    _check_csr(start, nbr, pos, 2.6 * dx)


@pytest.mark.parametrize('x0', [0.0, -0.37])
def test_periodic_x(x0):
    """Periodic x on [x0, x0 + px), particles packed near both ends (minimum image); exact vs
    brute force with the same period. Also checks pairs across the seam exist."""
    rng = np.random.default_rng(12)
    px, rc = 0.5, 0.07
    pos = np.column_stack([x0 + rng.uniform(0.0, px, 400), rng.uniform(0.0, 0.3, 400)])
    ends = np.column_stack([x0 + np.r_[rng.uniform(0.0, 0.02, 30), px - rng.uniform(0, 0.02, 30)],
                            rng.uniform(0.0, 0.3, 60)])
    edge = np.array([[x0, 0.1], [x0 + px * (1 - 1e-15), 0.1], [x0 + 1e-12, 0.15]])
    pos = np.concatenate([pos, ends, edge])
    pos[:, 0] = np.minimum(pos[:, 0], x0 + px * (1 - 1e-15))
    start, nbr, _ = neighbours.neighbour_list(pos, rc, px=px, x0=x0)
    ref = _check_csr(start, nbr, pos, rc, px)
    n = pos.shape[0]
    assert (n - 3, n - 2) in ref and (n - 2, n - 3) in ref
    seam = [(i, j) for i, j in ref if abs(pos[i, 0] - pos[j, 0]) > px / 2]
    assert len(seam) > 50


def test_periodic_x_with_coarse_cells():
    """Period not a multiple of rc (cell side px / floor(px / rc) > rc) and exactly 3 cells."""
    rng = np.random.default_rng(13)
    for px, rc in ((0.35, 0.1), (0.3, 0.1 - 1e-9)):
        pos = np.column_stack([rng.uniform(0.0, px, 300), rng.uniform(0.0, 0.4, 300)])
        start, nbr, _ = neighbours.neighbour_list(pos, rc, px=px)
        _check_csr(start, nbr, pos, rc, px)


@pytest.mark.parametrize('z0', [0.0, 0.21])
def test_doubly_periodic(z0):
    """Periodic in x and z (a Taylor-Green box, periods 0.5 and 0.4 with different cell
    heights), particles packed near every edge and corner: exact vs brute force with both
    minimum images, also with positions a period outside the box; pairs across the z seam and
    across the corner exist; cell_order sorts."""
    rng = np.random.default_rng(21)
    px, pz, rc = 0.5, 0.4, 0.07
    pos = np.column_stack([rng.uniform(0.0, px, 500), z0 + rng.uniform(0.0, pz, 500)])
    corners = np.array([[0.005, z0 + 0.005], [px - 0.005, z0 + pz - 0.005],
                        [0.005, z0 + pz - 0.005], [px - 0.005, z0 + 0.005]])
    pos = np.concatenate([pos, corners])
    start, nbr, _ = neighbours.neighbour_list(pos, rc, px=px, pz=pz, z0=z0)
    ref = neighbours.brute_force_pairs(pos, rc, px, pz)
    assert _pairs(start, nbr) == ref
    n = pos.shape[0]
    assert {(n - 4, n - 3), (n - 4, n - 2), (n - 4, n - 1)} <= ref
    assert len([1 for i, j in ref if abs(pos[i, 1] - pos[j, 1]) > pz / 2]) > 50
    # positions a period outside the box (a guard's push across the seam is wrapped only by
    # the next advection) give the same pairs
    off = pos.copy()
    off[::3, 0] += px
    off[1::3, 0] -= px
    off[::4, 1] -= pz
    off[2::5, 1] += pz
    assert _pairs(*neighbours.neighbour_list(off, rc, px=px, pz=pz, z0=z0)[:2]) == ref
    assert _pairs(*neighbours.neighbour_list(off, rc, px=px, pz=pz, z0=z0,
                                             serial=True)[:2]) == ref
    order = neighbours.cell_order(pos, rc, px=px, pz=pz, z0=z0)
    assert np.array_equal(np.sort(order), np.arange(n))
    inv = np.argsort(order)
    assert _pairs(*neighbours.neighbour_list(pos[order], rc, px=px, pz=pz, z0=z0)[:2]) == \
        {(int(inv[i]), int(inv[j])) for i, j in ref}


def test_duplicates_and_coincident_points():
    """Coincident points are neighbours of each other (r = 0 < rc) but never of themselves."""
    rng = np.random.default_rng(14)
    base = rng.uniform(0.0, 0.2, (150, 2))
    pos = np.concatenate([base, base[:40], base[:5], np.full((6, 2), 0.1)])
    start, nbr, _ = neighbours.neighbour_list(pos, 0.03)
    ref = _check_csr(start, nbr, pos, 0.03)
    n = pos.shape[0]
    for k in range(n - 6, n):
        assert {j for i, j in ref if i == k} >= set(range(n - 6, n)) - {k}


def test_width_growth():
    """Initial width 4 with ~28 neighbours per particle: the capacity grows, result exact."""
    dx = 0.01
    pos = _lattice(20, 20, dx) + np.random.default_rng(15).uniform(-0.1, 0.1, (400, 2)) * dx
    start, nbr, _ = neighbours.neighbour_list(pos, 3.0 * dx, width=4)
    assert np.diff(start).max() > 4
    _check_csr(start, nbr, pos, 3.0 * dx)
    s2, n2, _ = neighbours.neighbour_list(pos, 3.0 * dx)
    assert np.array_equal(start, s2) and np.array_equal(nbr, n2)


@pytest.mark.parametrize('regular', [False, True])
def test_width_exactly_full(regular):
    """A capacity that the fullest particles fill exactly: their last neighbour must survive
    the candidates scanned after it (the branch-free scan writes every candidate at the next
    free slot), moving and lattice particles alike."""
    rng = np.random.default_rng(16)
    dx = 0.01
    pos = _lattice(20, 20, dx) + rng.uniform(-0.3, 0.3, (400, 2)) * dx
    rc = 2.6 * dx
    counts = np.zeros(400, int)
    for i, _ in neighbours.brute_force_pairs(pos, rc):
        counts[i] += 1
    full = int(counts.max())
    assert np.count_nonzero(counts == full) >= 1
    flags = np.full(400, regular)
    start, nbr, _ = neighbours.neighbour_list(pos, rc, width=full, regular=flags)
    _check_csr(start, nbr, pos, rc)


def test_cell_order_permutation():
    """cell_order is a permutation; neighbour_list on permuted positions gives the same pair set
    mapped through the permutation (exact); row-major cell order is non-decreasing."""
    rng = np.random.default_rng(16)
    pos = rng.uniform(0.0, 0.5, (500, 2))
    rc = 0.05
    order = neighbours.cell_order(pos, rc)
    assert np.array_equal(np.sort(order), np.arange(500))
    _, _, cell_of = neighbours.neighbour_list(pos, rc)
    assert np.all(np.diff(cell_of[order]) >= 0)
    ref = _pairs(*neighbours.neighbour_list(pos, rc)[:2])
    sp, nbp, _ = neighbours.neighbour_list(pos[order], rc)
    mapped = {(int(order[a]), int(order[b])) for a, b in _pairs(sp, nbp)}
    assert mapped == ref
    # periodic variant
    op = neighbours.cell_order(pos, rc, px=0.5)
    assert np.array_equal(np.sort(op), np.arange(500))
    refp = _pairs(*neighbours.neighbour_list(pos, rc, px=0.5)[:2])
    sp, nbp, _ = neighbours.neighbour_list(pos[op], rc, px=0.5)
    assert {(int(op[a]), int(op[b])) for a, b in _pairs(sp, nbp)} == refp


@pytest.mark.parametrize('px', [0.1, 0.25, 0.2999])
def test_short_period_raises(px):
    """A periodic length under three cut-off radii (rc = 0.1) raises ValueError."""
    pos = np.random.default_rng(17).uniform(0.0, 0.1, (20, 2))
    with pytest.raises(ValueError):
        neighbours.neighbour_list(pos, 0.1, px=px)
    with pytest.raises(ValueError):
        neighbours.cell_order(pos, 0.1, px=px)


def test_linear_cost_pair_count():
    """O(N): pairs per particle on a square lattice (rc = 2.6 dx: 20 interior neighbours) at
    N = 2,000 and 20,000 differ by < 8 % (boundary fraction only) and never exceed the interior
    count; the 20,000 list equals cKDTree's pair set (exact)."""
    dx = 0.01
    rc = 2.6 * dx
    interior = sum(1 for i in range(-3, 4) for j in range(-3, 4)
                   if 0 < i * i + j * j < 2.6 ** 2)
    per = []
    for nx, nz in ((50, 40), (160, 125)):
        pos = _lattice(nx, nz, dx)
        start, nbr, _ = neighbours.neighbour_list(pos, rc)
        assert np.diff(start).max() == interior
        per.append(nbr.size / pos.shape[0])
    assert per[0] < per[1] <= interior
    assert per[1] / per[0] < 1.08
    tree = cKDTree(pos)
    pairs = tree.query_pairs(rc * (1 - 1e-9), output_type='ndarray')
    ref = set(zip(pairs[:, 0].tolist(), pairs[:, 1].tolist()))
    ref |= {(j, i) for i, j in ref}
    assert _pairs(start, nbr) == ref


@pytest.mark.parametrize('far', [(1e6, 0.1), (0.1, -1e6), (-1e6, 1e6)])
def test_extent_bounds_grid_with_runaway_particle(far):
    """extent = (x0, x1, z0, z1): one particle at ~1e6 (outside) is binned into a border cell;
    the list still equals brute force exactly, that particle has no neighbours, and the grid
    has at most (width/rc + 2) x (height/rc + 2) cells (without extent it would have ~1e8);
    cell_order with the same extent is a permutation."""
    rng = np.random.default_rng(18)
    rc = 0.05
    extent = (-0.1, 0.4, -0.1, 0.4)
    pos = np.concatenate([rng.uniform(0.0, 0.3, (300, 2)), [far]])
    g = neighbours.CellGrid(pos, rc, extent=extent)
    assert g.nx * g.nz <= (0.5 / rc + 2) ** 2
    start, nbr, _ = neighbours.neighbour_list(pos, rc, extent=extent)
    _check_csr(start, nbr, pos, rc)
    assert start[-1] - start[-2] == 0 and not np.any(nbr == 300)
    order = neighbours.cell_order(pos, rc, extent=extent)
    assert np.array_equal(np.sort(order), np.arange(301))


@pytest.mark.parametrize('px', [0.0, 0.3])
def test_extent_smaller_than_cloud(px):
    """Many particles beyond a small extent (0.1..0.2 in both axes, cloud 0..0.3): the clamped
    border cells hold several cells' worth of particles; the list equals brute force exactly
    (also periodic in x, where the extent bounds z only)."""
    rng = np.random.default_rng(19)
    rc = 0.04
    pos = rng.uniform(0.0, 0.3, (400, 2))
    pos[:, 0] = np.minimum(pos[:, 0], 0.3 * (1 - 1e-15))
    extent = (0.1, 0.2, 0.1, 0.2)
    g = neighbours.CellGrid(pos, rc, px=px, extent=extent)
    assert g.nz <= 0.1 / rc + 2
    start, nbr, _ = neighbours.neighbour_list(pos, rc, px=px, extent=extent)
    _check_csr(start, nbr, pos, rc, px)


def test_nearest_matches_a_kd_tree():
    """neighbours.nearest: the nearest particle within rc of each point (as a k-d tree finds
    it), -1 beyond rc."""
    rng = np.random.default_rng(11)
    pos = rng.uniform(0.0, 1.0, size=(2000, 2))
    points = np.vstack([rng.uniform(0.2, 0.4, size=(30, 2)), [[5.0, 5.0]]])
    got = neighbours.nearest(pos, points, 0.05)
    d, want = cKDTree(pos).query(points)
    want = np.where(d < 0.05, want, -1)
    np.testing.assert_array_equal(got, want)
    assert got[-1] == -1 and (got[:-1] >= 0).all()
    assert neighbours.nearest(pos, np.zeros((0, 2)), 0.05).shape == (0,)
