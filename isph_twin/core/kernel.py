"""Wendland C2 smoothing kernel in two dimensions.

    W(r, h) = sigma (1 - q/2)^4 (1 + 2 q),   q = r/h in [0, 2],   sigma = 7 / (4 pi h^2)

(Wendland 1995; normalisation for 2-D as in Dehnen & Aly 2012, MNRAS 425, 1068, Table 1 with
H = 2h). Its derivative is

    dW/dr = -5 sigma q (1 - q/2)^3 / h,

so the gradient is a scalar times the separation vector,

    grad_i W_ij = (dW/dr) r_ij / r = -(5 sigma / h^2) (1 - q/2)^3 r_ij,   r_ij = r_i - r_j,

which is regular at r = 0 (no division by r). The support radius is 2h.

q is evaluated as r * (1 / h): the reciprocal is loop-invariant in every pass over the pairs,
so the compiler keeps one multiplication per pair instead of a division (shift_particles, one
thread, jet twin: about 10 % of the pass), in exact IEEE arithmetic, so that the one-thread and
the parallel copies of a pass still give the same bits (test_serial_passes.py). The support's
end is tested on r itself (r >= 2h), so W is exactly 0 from there on.
"""

import math

import numba as nb
import numpy as np

SUPPORT = 2.0  # support radius in units of h


@nb.njit(cache=True, fastmath=False, inline='always')
def w_c2(r, h):
    """Kernel value W(r, h)."""
    if r >= SUPPORT * h:
        return 0.0
    q = r * (1.0 / h)
    t = 1.0 - 0.5 * q
    return 7.0 / (4.0 * math.pi * h * h) * t * t * t * t * (1.0 + 2.0 * q)


@nb.njit(cache=True, fastmath=False, inline='always')
def gradw_factor(r, h):
    """Scalar g(r) with grad_i W_ij = g(r) * r_ij (see module docstring)."""
    if r >= SUPPORT * h:
        return 0.0
    q = r * (1.0 / h)
    t = 1.0 - 0.5 * q
    return -5.0 * 7.0 / (4.0 * math.pi * h * h) / (h * h) * t * t * t


@nb.njit(cache=True, fastmath=False, inline='always')
def w_and_gradw(r, h):
    """(W(r, h), g(r)) together, sharing the common factors."""
    if r >= SUPPORT * h:
        return 0.0, 0.0
    q = r * (1.0 / h)
    t = 1.0 - 0.5 * q
    sig = 7.0 / (4.0 * math.pi * h * h)
    t3 = t * t * t
    return sig * t3 * t * (1.0 + 2.0 * q), -5.0 * sig / (h * h) * t3


def w_c2_np(r, h):
    """Numpy reference of :func:`w_c2` (array input)."""
    r = np.asarray(r, dtype=float)
    q = r * (1.0 / h)
    t = np.where(r >= SUPPORT * h, 0.0, 1.0 - 0.5 * q)
    return 7.0 / (4.0 * np.pi * h * h) * t ** 4 * (1.0 + 2.0 * q)


def gradw_factor_np(r, h):
    """Numpy reference of :func:`gradw_factor`."""
    r = np.asarray(r, dtype=float)
    q = r * (1.0 / h)
    t = np.where(r >= SUPPORT * h, 0.0, 1.0 - 0.5 * q)
    return -35.0 / (4.0 * np.pi * h ** 4) * t ** 3


def lattice_number_density(dx, h):
    """Sum of W over a full square lattice of spacing dx around one particle (self included).

    This is the full-support number density n0 the free-surface test compares against.
    """
    m = int(math.ceil(SUPPORT * h / dx)) + 1
    ii, jj = np.meshgrid(np.arange(-m, m + 1), np.arange(-m, m + 1), indexing='ij')
    r = dx * np.hypot(ii, jj)
    return float(np.sum(w_c2_np(r, h)))
