"""Pressure solve: numba AMG-preconditioned CG (core/amgcg.py) and PressureSolver."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from isph_twin import cases
from isph_twin import params
from isph_twin.core import ppe
from isph_twin.core.amgcg import AMGCG


def _poisson(m):
    """5-point Laplacian with Dirichlet boundary on an m x m grid (SPD, condition ~ m^2)."""
    t = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(m, m))
    eye = sp.eye(m)
    return (sp.kron(eye, t) + sp.kron(t, eye)).tocsr()


def _captured_ppe(width, dx, steps=3):
    """The PPE matrix and right-hand side of a hydrostatic tank after a few steps."""
    cfg = params.defaults()
    cfg.update({'solver.dx': dx, 'hydrostatic.width': width, 'hydrostatic.depth': width})
    case = cases.build('hydrostatic', cfg)
    got = {}
    orig = case.model.ppe.solve

    def spy(A, b, x0):
        got['A'], got['b'] = A.copy(), b.copy()
        return orig(A, b, x0)

    case.model.ppe.solve = spy
    for _ in range(steps):
        case.model.step()
    return got['A'], got['b']


def test_amgcg_solves_poisson():
    """AMG-PCG reaches the requested relative residual 1e-8 on a 2-D Poisson problem and agrees
    with a direct solve (scipy spsolve) to 1e-6 relative."""
    A = _poisson(60)
    rng = np.random.default_rng(0)
    b = rng.normal(size=A.shape[0])
    x, it, res = AMGCG(A).solve(A, b, np.zeros_like(b), 1e-8, 200)
    assert res <= 1e-8
    assert np.linalg.norm(b - A @ x) / np.linalg.norm(b) <= 1.0001e-8
    xd = spla.spsolve(A.tocsc(), b)
    assert np.linalg.norm(x - xd) / np.linalg.norm(xd) < 1e-6
    assert it < 30


def test_adapted_hierarchy_still_converges():
    """After AMGCG.adapt (rows dropped along one edge as an outlet does, rows appended as an
    inlet does) the reused hierarchy still preconditions CG on the new matrix: it reaches 1e-8
    and agrees with a direct solve, within twice the fresh hierarchy's iterations plus 5 (the
    rebuild trigger of PressureSolver); measured 19 against 8. (Rows dropped at random all
    over the grid are not what it is for: 29 iterations.)"""
    A = _poisson(40)
    n = A.shape[0]
    rng = np.random.default_rng(1)
    gone = np.arange(40) * 40 + 39              # the last column of the grid: the outlet side
    gone = np.concatenate([gone, gone[rng.choice(40, 20, replace=False)] - 1])
    keep = np.setdiff1d(np.arange(n), gone)
    B = A[keep][:, keep]
    m = 40                                   # new rows: a chain coupled to the last kept rows
    C = sp.diags([-1.0, 4.0, -1.0], [-1, 0, 1], shape=(m, m))
    link = sp.csr_matrix((-np.ones(m), (np.arange(m), np.arange(B.shape[0] - m, B.shape[0]))),
                         shape=(m, B.shape[0]))
    A2 = sp.bmat([[B, link.T], [link, C]], format='csr')
    b = rng.normal(size=A2.shape[0])
    h = AMGCG(A)
    h.adapt(keep, m)
    x, it, res = h.solve(A2, b, np.zeros_like(b), 1e-8, 300)
    assert res <= 1e-8
    xd = spla.spsolve(A2.tocsc(), b)
    assert np.linalg.norm(x - xd) / np.linalg.norm(xd) < 1e-6
    _, it_fresh, _ = AMGCG(A2).solve(A2, b, np.zeros_like(b), 1e-8, 300)
    assert it <= 2 * it_fresh + 5, (it, it_fresh)
    with pytest.raises(ValueError, match='differs'):
        h.solve(A, np.ones(n), np.zeros(n), 1e-8, 10)


def test_adapt_of_a_one_level_hierarchy_means_a_new_setup():
    """Below max_coarse rows the hierarchy is one dense level, which cannot follow a change of
    size: PressureSolver.adapt then asks for a new setup instead."""
    A = _poisson(10)
    solver = ppe.PressureSolver('rs_numba', 1e-8, 100, 20)
    b = np.ones(A.shape[0])
    solver.solve(A, b, np.zeros_like(b))
    assert solver._ml.nlev == 1 and not solver.needs_rebuild
    solver.adapt(np.arange(A.shape[0] - 3), 0)
    assert solver.needs_rebuild


def test_iterations_flat_in_n():
    """Multigrid preconditioning keeps the iteration count nearly flat in N: from a 0.2 m to a
    0.6 m tank at the same spacing (9x the unknowns), iterations to 1e-6 grow by at most 50 %
    (Jacobi-CG grows about as N^0.45, NOTES-performance)."""
    its = []
    for width in (0.2, 0.6):
        A, b = _captured_ppe(width, 0.01)
        _, it, res = AMGCG(A).solve(A, b, np.zeros_like(b), 1e-6, 300)
        assert res <= 1e-6
        its.append(it)
    assert its[1] <= 1.5 * its[0] + 1, its


@pytest.mark.parametrize('method', ['rs_numba', 'ruge_stuben', 'smoothed_aggregation', 'jacobi'])
def test_pressure_solver_methods_agree(method):
    """Every preconditioner option solves the same PPE to its tolerance; solutions agree with a
    direct solve to 1e-4 relative (tolerance 1e-7)."""
    A, b = _captured_ppe(0.2, 0.01)
    xd = spla.spsolve(A.tocsc(), b)
    s = ppe.PressureSolver(method, tol=1e-7, maxiter=2000)
    x, it, res, did_setup = s.solve(A, b, np.zeros_like(b))
    assert did_setup and res <= 1e-7
    assert np.linalg.norm(x - xd) / np.linalg.norm(xd) < 1e-4


def _dam_break_matrices(first, last):
    """PPE matrices of a collapsing column at steps ``first`` and ``last`` (same ordering: the
    particles are re-ordered only at hierarchy rebuilds, every solver.amg_rebuild_every steps)."""
    cfg = params.defaults()
    cfg['solver.dx'] = cfg['dam_break.width'] / 20
    case = cases.build('dam_break', cfg)
    got = []
    orig = case.model.ppe.solve

    def spy(A, b, x0):
        got.append((A.copy(), b.copy()))
        return orig(A, b, x0)

    case.model.ppe.solve = spy
    for _ in range(last + 1):
        case.model.step()
    return got[first], got[last]


def test_hierarchy_reuse_and_warm_start():
    """A hierarchy built for one step's matrix preconditions the matrix of 8 steps later (a
    collapsing column) within twice the fresh iteration count + 2; a warm start from the
    solution needs fewer iterations than a cold one; the hierarchy is rebuilt after
    rebuild_every solves."""
    (A, b), (A2, b2) = _dam_break_matrices(11, 19)
    s = ppe.PressureSolver('rs_numba', tol=1e-6, rebuild_every=3)
    x, it0, _, setup = s.solve(A, b, np.zeros_like(b))
    assert setup
    _, it1, res1, setup = s.solve(A2, b2, np.zeros_like(b2))
    assert not setup and res1 <= 1e-6 and it1 <= 2 * it0 + 2, (it0, it1)
    x2, _, _, _ = s.solve(A2, b2, np.zeros_like(b2))
    _, it3, _, setup = s.solve(A2, b2, x2)
    assert setup and it3 < it1


def test_nonfinite_input_reported():
    """A non-finite right-hand side returns NaN and residual NaN instead of raising, so the step
    can report a diverged state."""
    A = _poisson(10)
    b = np.ones(A.shape[0])
    b[3] = np.nan
    x, it, res, _ = ppe.PressureSolver().solve(A, b, np.zeros_like(b))
    assert np.isnan(res) and np.isnan(x).all()


def test_state_dict_round_trip_and_refusal():
    """PressureSolver.state_dict / load_state_dict (the state protocol the checkpoint uses): a
    solver loaded from another's state has the same hierarchy and counters and solves to the
    same iterate bit for bit; a state for another row count, or with a missing pack, is
    refused with ValueError and changes nothing."""
    A = _poisson(30)
    b = np.random.default_rng(2).normal(size=A.shape[0])
    src = ppe.PressureSolver('rs_numba', tol=1e-8)
    src.solve(A, b, np.zeros_like(b))
    state = src.state_dict(A.shape[0])
    assert state['hierarchy'] is not None and state['setups'] == 1
    dst = ppe.PressureSolver('rs_numba', tol=1e-8)
    dst.load_state_dict(state, A.shape[0])
    assert not dst.needs_rebuild and dst.state_dict(A.shape[0])['age'] == state['age']
    x1, it1, _, setup1 = src.solve(A, b, np.zeros_like(b))
    x2, it2, _, setup2 = dst.solve(A, b, np.zeros_like(b))
    assert not setup1 and not setup2 and it1 == it2 and np.array_equal(x1, x2)
    assert ppe.PressureSolver('rs_numba').state_dict(A.shape[0])['hierarchy'] is None
    other = ppe.PressureSolver('rs_numba')
    with pytest.raises(ValueError, match='does not fit'):
        other.load_state_dict(state, A.shape[0] + 1)
    broken = dict(state, hierarchy=dict(state['hierarchy'], packs={}))
    with pytest.raises(ValueError, match='incomplete'):
        other.load_state_dict(broken, A.shape[0])
    assert other.needs_rebuild and other.setups == 0


def test_soft_surface_rows_keep_the_matrix_symmetric_and_stiffen_to_the_hard_switch(
        monkeypatch):
    """solver.surface_ramp (default 0.1): a free-surface row whose number density lies within
    the ramp below surface_beta is solved with a tie to its surface value instead of being fixed
    to it. On the dam break's surface at T = 3.7 (t = 0.2 s, a/dx = 20): soft rows exist; the
    matrix stays symmetric; rows that are neither soft nor next to a soft row are the hard
    switch's (ramp 0) rows exactly; the soft rows' pressures differ from the hard switch's; and
    with the tie made stiff (soft x 1e9, the Dirichlet limit theta -> 0) the solution is the
    hard switch's within 1e-6 of the largest pressure."""
    from isph_twin.core import sph
    cfg = params.defaults()
    cfg.update({'case': 'dam_break', 'solver.dx': 0.05715 / 20})
    case = cases.build('dam_break', cfg)
    model = case.model
    while model.state.t < 0.2:
        model.step()
    kept = model.state_dict()
    kept['state'] = {k: np.copy(v) for k, v in kept['state'].items()}
    systems = {}
    real = [(ns, ns.surface_ramp) for ns in (sph, sph.SERIAL)]

    def capture(name, ramp, stiff=1.0):
        for ns, f in real:
            def ramp_fn(*a, f=f):
                n = f(*a)
                a[-1][:] *= stiff
                return n
            monkeypatch.setattr(ns, 'surface_ramp', ramp_fn)
        model.load_state_dict(kept)
        model.surface_ramp = ramp
        orig = model.ppe.solve
        got = {}

        def spy(A, b, x0):
            got['A'] = sp.csr_matrix(A if sp.issparse(A) else A.scipy(), copy=True)
            got['b'] = b.copy()
            return orig(A, b, x0)
        monkeypatch.setattr(model.ppe, 'solve', spy)
        model.step()
        monkeypatch.undo()
        got['soft'] = model.soft.copy() if ramp > 0 else np.zeros(model.state.n)
        got['x'] = spla.spsolve(got['A'].tocsc(), got['b'])
        systems[name] = got

    capture('hard', 0.0)
    capture('soft', 0.1)
    capture('stiff', 0.1, stiff=1e9)
    soft = systems['soft']['soft'] > 0
    assert soft.sum() >= 5
    A, A0 = systems['soft']['A'], systems['hard']['A']
    assert abs(A - A.T).max() <= 1e-12 * abs(A).max()
    near = soft | np.asarray((abs(A0) + abs(A))[:, soft].sum(axis=1)).ravel().astype(bool)
    far = ~near
    assert far.sum() > 0.5 * model.state.n
    diff = (A - A0)[far]
    assert abs(diff).max() == 0.0
    assert np.array_equal(systems['soft']['b'][far], systems['hard']['b'][far])
    x0, xs = systems['hard']['x'], systems['stiff']['x']
    assert np.abs(xs - x0).max() <= 1e-6 * np.abs(x0).max()
    assert np.abs(systems['soft']['x'] - x0)[soft].max() > 1e-3 * np.abs(x0).max()
