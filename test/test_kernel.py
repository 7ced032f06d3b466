"""Wendland C2 kernel in 2-D (isph_twin.core.kernel): normalisation, moments, implementations.

Reference: Wendland (1995); 2-D normalisation sigma = 7 / (4 pi h^2) (Dehnen & Aly 2012,
MNRAS 425, 1068, Table 1). Integrals use a polar tensor-product rule: Gauss-Legendre in r (the
integrands are polynomials in r of degree <= 8 on [0, 2h], integrated exactly by 16 nodes) and
the trapezoidal rule in theta (exact for trigonometric polynomials of degree < the node count).
"""

import math

import numpy as np
import pytest
from scipy import integrate

from isph_twin.core import kernel

H = 0.013  # a smoothing length of the order used in the cases [m]


def _polar_grid(h, nr=16, nt=64):
    """Nodes (x, z) and weights of the polar rule on the disc r < 2h."""
    xg, wg = np.polynomial.legendre.leggauss(nr)
    rc = kernel.SUPPORT * h
    r = 0.5 * rc * (xg + 1.0)
    wr = 0.5 * rc * wg
    th = 2.0 * np.pi * np.arange(nt) / nt
    rr, tt = np.meshgrid(r, th, indexing='ij')
    w = (wr[:, None] * rr) * (2.0 * np.pi / nt)
    return rr * np.cos(tt), rr * np.sin(tt), rr, w


def test_normalisation_quad():
    """Int W dA = 2 pi int_0^2h W r dr = 1 (scipy.integrate.quad); tol 1e-6."""
    for h in (1.0, H):
        val, _ = integrate.quad(lambda r: 2.0 * math.pi * r * kernel.w_c2_np(r, h),
                                0.0, kernel.SUPPORT * h, epsabs=1e-13, epsrel=1e-13)
        assert abs(val - 1.0) < 1e-6


def test_normalisation_polar_grid():
    """Int W dA = 1 on the polar rule (independent 2-D quadrature); tol 1e-6."""
    x, z, r, w = _polar_grid(H)
    val = np.sum(w * kernel.w_c2_np(r, H))
    assert abs(val - 1.0) < 1e-6


def test_gradient_moments():
    """Int grad W dA = 0 (tol 1e-10 * int |grad W| dA) and Int r_a dW/dr_b dA = -delta_ab.

    The second is the identity that makes the SPH gradient consistent (integration by parts of
    int r_a d_b W dA with W = 0 on the support boundary); tol 1e-5. grad W = g(r) r (kernel.py).
    """
    x, z, r, w = _polar_grid(H)
    g = kernel.gradw_factor_np(r, H)
    gx, gz = g * x, g * z
    scale = np.sum(w * np.hypot(gx, gz))
    assert scale > 0.1 / H
    assert abs(np.sum(w * gx)) < 1e-10 * scale
    assert abs(np.sum(w * gz)) < 1e-10 * scale
    assert abs(np.sum(w * x * gx) + 1.0) < 1e-5
    assert abs(np.sum(w * z * gz) + 1.0) < 1e-5
    assert abs(np.sum(w * x * gz)) < 1e-5
    assert abs(np.sum(w * z * gx)) < 1e-5


def test_first_moment_quad():
    """Int x dW/dx dA = pi int_0^2h g(r) r^3 dr = -1 (scipy.integrate.quad); tol 1e-5."""
    val, _ = integrate.quad(lambda r: math.pi * r ** 3 * kernel.gradw_factor_np(r, H),
                            0.0, kernel.SUPPORT * H, epsabs=1e-13, epsrel=1e-13)
    assert abs(val + 1.0) < 1e-5


def test_numba_matches_numpy_reference():
    """Numba w_c2 / gradw_factor equal w_c2_np / gradw_factor_np at 1000 random radii in
    [0, 2.3h) (support end crossed); reference: the numpy functions; rtol 1e-12."""
    rng = np.random.default_rng(1)
    r = rng.uniform(0.0, 2.3 * H, 1000)
    r[:3] = (0.0, 2.0 * H, 2.0 * H * (1 - 1e-12))
    w = np.array([kernel.w_c2(x, H) for x in r])
    g = np.array([kernel.gradw_factor(x, H) for x in r])
    np.testing.assert_allclose(w, kernel.w_c2_np(r, H), rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(g, kernel.gradw_factor_np(r, H), rtol=1e-12, atol=0.0)
    outside = r >= 2.0 * H
    assert outside.any() and np.all(w[outside] == 0.0) and np.all(g[outside] == 0.0)
    assert kernel.w_c2(0.0, H) == pytest.approx(7.0 / (4.0 * math.pi * H * H), rel=1e-15)


def test_gradient_factor_is_finite_difference_of_w():
    """g(r) = (dW/dr) / r: central difference of W (step 1e-6 h) divided by r at 200 radii in
    [0.05h, 1.9h]; reference: finite difference of kernel.w_c2; rtol 1e-5."""
    rng = np.random.default_rng(2)
    r = rng.uniform(0.05 * H, 1.9 * H, 200)
    d = 1e-6 * H
    fd = np.array([(kernel.w_c2(x + d, H) - kernel.w_c2(x - d, H)) / (2.0 * d) / x for x in r])
    g = np.array([kernel.gradw_factor(x, H) for x in r])
    np.testing.assert_allclose(g, fd, rtol=1e-5)


@pytest.mark.parametrize('dx', [1.0, 0.01, 0.002])
def test_lattice_number_density(dx):
    """Lattice sum n0 dx^2 at h = 1.3 dx approximates Int W dA = 1.

    Reference: an independent double loop over the lattice (rtol 1e-12) and the integral 1.
    The lattice bias at h/dx = 1.3 is +1.047 % (not the 0.3 % quoted in sph.assemble_ppe), so
    the tolerance against 1 is 1.1 % here; it is < 1 % from h/dx = 1.33 on and decreases
    with h/dx (checked in test_lattice_bias_decreases).
    """
    h = 1.3 * dx
    n0 = kernel.lattice_number_density(dx, h)
    ref = sum(kernel.w_c2(dx * math.hypot(i, j), h) for i in range(-4, 5) for j in range(-4, 5))
    assert n0 == pytest.approx(ref, rel=1e-12)
    assert abs(n0 * dx * dx - 1.0) < 0.011


def test_lattice_bias_decreases():
    """|n0 dx^2 - 1| < 1 % for h/dx >= 1.33 and decreases monotonically with h/dx (tol: strict
    decrease; reference: Int W dA = 1)."""
    fac = [1.33, 1.4, 1.5, 1.75, 2.0]
    err = [abs(kernel.lattice_number_density(0.01, f * 0.01) * 1e-4 - 1.0) for f in fac]
    assert max(err) < 0.01
    assert all(a > b for a, b in zip(err, err[1:]))
