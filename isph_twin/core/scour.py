"""Sand-bed threshold physics for the scour model (numpy, with the formula as a numba scalar
function that the bed update's kernels call).

Critical velocity of a bed grain (sliding-detachment balance of the seed, equation 3):

    u_bc = sqrt( 2 A3 (mu_f cos(theta) - sin(theta)) (rho_sp/rho_l - 1) g d
                 / ( eps_s (C_D + mu_f C_L) A2 ) ),

derived from drag 1/2 rho C_D eps_s A2 d^2 u^2, lift 1/2 rho C_L eps_s A2 d^2 u^2 and submerged
weight (rho_sp - rho_l) g A3 d^3 on a grain resting on a slope theta with friction mu_f
(F_D + W' sin(theta) = mu_f (W' cos(theta) - F_L)). A2 = pi/4 and A3 = pi/6 are the area and
volume factors of a sphere; eps_s is the shielding (exposed fraction). The threshold vanishes at
theta = arctan(mu_f), where a grain slides under its own weight (the formula is taken as 0 there
and beyond). With the seed's parameters (mu_f = 1, d = 0.84 mm, rho_sp = 1.6 g/cm^3,
eps_s = 0.4, C_D = C_L = 0.4) u_bc = 0.1435 m/s on a flat bed.

Fall velocity of a suspended grain (Rubey 1933, Am. J. Sci. 25, 325):

    w_s = F sqrt((s - 1) g d),   F = sqrt(2/3 + K) - sqrt(K),   K = 36 nu^2 / ((s - 1) g d^3),

s = rho_sp/rho_l; 0.051 m/s for the seed's sand in water at nu = 1e-6 m^2/s.
"""

import math

import numba as nb
import numpy as np

A2_SPHERE = math.pi / 4.0
A3_SPHERE = math.pi / 6.0


def critical_velocity(theta=0.0, mu_f=1.0, d=0.84e-3, rho_sp=1600.0, rho_l=1000.0, g=9.81,
                      eps_s=0.4, c_d=0.4, c_l=0.4, a2=A2_SPHERE, a3=A3_SPHERE):
    """u_bc [m/s] for bed slope ``theta`` [rad] (scalar or array); 0 where the grain slides
    under its own weight (mu_f cos(theta) <= sin(theta)). Raises ValueError for non-physical
    parameters."""
    for name, v in (('d', d), ('g', g), ('eps_s', eps_s), ('rho_l', rho_l), ('a2', a2),
                    ('a3', a3)):
        if not v > 0.0:
            raise ValueError(f'critical_velocity: {name} must be positive, got {v}')
    if rho_sp <= rho_l:
        raise ValueError(f'critical_velocity: grain density {rho_sp} must exceed {rho_l}')
    if mu_f < 0.0 or c_d < 0.0 or c_l < 0.0 or c_d + mu_f * c_l <= 0.0:
        raise ValueError('critical_velocity: mu_f, C_D, C_L must be >= 0 with C_D + mu_f C_L > 0')
    th = np.asarray(theta, dtype=float)
    u = np.empty(th.shape)
    _u_bc_array(th.ravel(), u.reshape(-1), mu_f, d, rho_sp, rho_l, g, eps_s, c_d, c_l, a2, a3)
    return float(u) if u.ndim == 0 else u


@nb.njit(cache=True)
def u_bc(theta, mu_f, d, rho_sp, rho_l, g, eps_s, c_d, c_l, a2, a3):
    """:func:`critical_velocity` of one slope, parameters unchecked (numba)."""
    resist = max(mu_f * math.cos(theta) - math.sin(theta), 0.0)
    u2 = 2.0 * a3 * resist * (rho_sp / rho_l - 1.0) * g * d / (eps_s * (c_d + mu_f * c_l) * a2)
    return math.sqrt(u2)


@nb.njit(cache=True)
def _u_bc_array(th, out, mu_f, d, rho_sp, rho_l, g, eps_s, c_d, c_l, a2, a3):
    for i in range(th.shape[0]):
        out[i] = u_bc(th[i], mu_f, d, rho_sp, rho_l, g, eps_s, c_d, c_l, a2, a3)


def fall_velocity(d=0.84e-3, rho_sp=1600.0, rho_l=1000.0, nu=1.0e-6, g=9.81):
    """Settling velocity w_s [m/s] of a grain (Rubey 1933)."""
    if not (d > 0.0 and nu > 0.0 and g > 0.0 and rho_sp > rho_l):
        raise ValueError('fall_velocity: need d, nu, g > 0 and rho_sp > rho_l')
    r = (rho_sp / rho_l - 1.0) * g
    k = 36.0 * nu * nu / (r * d ** 3)
    return (math.sqrt(2.0 / 3.0 + k) - math.sqrt(k)) * math.sqrt(r * d)


# Sumer, Truelsen, Sichmann & Fredsoe (2001, Coastal Eng. 42, 313), steady current: the onset of
# scour below a pipeline, U_cr^2 / (g D (1 - n)(s - 1)) = ONSET_A exp(ONSET_B e / D)
ONSET_A = 0.025
ONSET_B = 9.0


def pipeline_onset_velocity(diameter, embedment, porosity, rho_sp, rho_l=1000.0, g=9.81):
    """Current U_cr [m/s] above which scour breaks out below a pipeline of ``diameter`` D
    resting ``embedment`` e in a sand bed of ``porosity`` n and grain density ``rho_sp``
    (Sumer et al. 2001's criterion for currents, fitted to their tests for 0 <= e/D <= 0.5:
    the seepage that the pressure difference across the pipe drives under it, i.e. piping,
    starts the scour). An embedment below 0 (a gap under the pipe) counts as 0. Mao's (1986)
    pipe (D = 0.05 m, n = 0.4, quartz) resting on the bed: 0.110 m/s."""
    for name, v in (('diameter', diameter), ('g', g), ('rho_l', rho_l)):
        if not v > 0.0:
            raise ValueError(f'pipeline_onset_velocity: {name} must be positive, got {v}')
    if not 0.0 <= porosity < 1.0:
        raise ValueError(f'pipeline_onset_velocity: porosity must be in [0, 1), got {porosity}')
    if rho_sp <= rho_l:
        raise ValueError(f'pipeline_onset_velocity: grain density {rho_sp} must exceed {rho_l}')
    e = max(float(embedment), 0.0)
    s = rho_sp / rho_l
    return math.sqrt(ONSET_A * math.exp(ONSET_B * e / diameter) * g * diameter
                     * (1.0 - porosity) * (s - 1.0))
