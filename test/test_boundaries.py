"""Open boundaries (core/boundaries.py): inlet feed and outlet removal."""

import numpy as np
import pytest

from isph_twin import params
from isph_twin.core import geometry as geo
from isph_twin.core import sph
from isph_twin.core.boundaries import Inlet
from isph_twin.core.boundaries import remove_outside
from isph_twin.core.solver import ISPH


def _jet(w=-0.5, dx=0.01):
    """A downward jet from a 6 cm wide inlet at z = 0.3 m into a 0.4 m wide tank."""
    cfg = {k: v for k, v in params.defaults().items() if k.startswith(('solver.', 'porous.'))}
    cfg['solver.dx'] = dx
    inlet = Inlet(0.17, 0.23, 0.3, w, dx)
    feed = inlet.initial_rows()
    walls, normals = geo.tank(0.0, 0.4, 0.0, 0.5, dx, 3)
    st = geo.make_state(feed, walls, dx, 1000.0, fluid_vel=(0.0, w), wall_normals=normals)
    return ISPH(st, params.model_config(cfg), bounds=(-0.1, 0.5, -0.1, 0.6)), inlet


def test_inlet_feeds_its_flux():
    """The inlet adds whole rows at the rate |w| width / dx^2 particles per second: after t the
    injected count is within one row of |w| t width / dx^2; the particle count is the initial
    count plus the injected ones; buffer particles move at the inlet velocity."""
    model, inlet = _jet()
    n0 = model.state.n
    while model.state.t < 0.2:
        info = model.step()
        inlet.apply(model, info.dt)
    t = model.state.t
    expected = abs(inlet.w) * t * (inlet.x1 - inlet.x0) / inlet.dx ** 2
    assert abs(inlet.injected - expected) <= inlet.xs.size
    assert model.state.n == n0 + inlet.injected
    buf = model.state.kind == sph.INLET
    assert np.array_equal(buf, inlet.in_buffer(model.state.pos))
    assert buf.sum() >= 2 * inlet.xs.size
    np.testing.assert_allclose(model.state.vel[buf], [[0.0, inlet.w]] * int(buf.sum()))
    # the jet below the nozzle keeps moving down at about the feed speed (plus free fall)
    below = (model.state.kind == sph.FLUID) & (model.state.pos[:, 1] < 0.29)
    assert below.any()
    assert np.median(model.state.vel[below, 1]) < 0.8 * inlet.w


def test_outlet_removes_particles_and_model_keeps_running():
    """remove_outside takes out the particles beyond a box; the model runs on with the smaller
    state (the PPE hierarchy is rebuilt for the new size)."""
    model, inlet = _jet()
    while model.state.t < 0.08:          # the first water leaves the feed and falls below 0.28
        info = model.step()
        inlet.apply(model, info.dt)
    n = model.state.n
    removed = remove_outside(model, -1.0, 1.0, 0.28, 1.0)
    assert removed > 0 and model.state.n == n - removed
    for _ in range(5):
        info = model.step()
    assert np.isfinite(model.state.vel).all()
    assert len(np.unique(model.state.ids)) == model.state.n


def test_approach_profile_gives_the_log_law_shape_and_keeps_the_momentum():
    """ApproachProfile (the pipeline channel's approach flow): its shape's mean over the depth
    is 1 (trapezoid rule on 200,001 points, within 1e-4) and it is the log law u ~ ln(z/z0)
    (f(e z) - f(z) = 1 / (ln(H/z0) - 1)); in its zone (here wrapping across the seam of a 1-m
    channel) a uniform stream relaxes towards k f(z) by sin^2(pi s) (1 - exp(-dt/tau)), s its
    place along the zone, with k such that the streamwise momentum does not change (to 1e-12),
    so the profile turns towards the log law's (slow at the bed, fast above) and vertical
    motion decays by the same factor; at the zone's ends, outside it, for walls and sand,
    nothing changes. Repeated, the zone's profile converges to k f(z) with k its mean."""
    from types import SimpleNamespace
    from isph_twin.core.boundaries import ApproachProfile
    H, z0 = 0.23, 3.0e-5
    ap = ApproachProfile(0.5, -0.3, H, z0, 0.02, 1.0)       # zone [0.5, 0.7) = [0.5, 0.6) + seam
    z = np.linspace(0.0, H, 200001)
    assert np.trapezoid(ap.shape(z), z) / H == pytest.approx(1.0, rel=1e-4)
    assert ap.shape(0.01 * np.e) - ap.shape(0.01) == pytest.approx(
        1.0 / (np.log(H / z0) - 1.0), rel=1e-12)
    zone = np.array([[0.55, 0.005], [0.58, 0.05], [-0.35, 0.15], [-0.32, 0.2], [0.6, 0.1]])
    other = np.array([[0.5, 0.05], [0.0, 0.05], [0.6, 0.05], [0.6, 0.05]])
    pos = np.concatenate([zone, other])
    kind = np.array([sph.FLUID] * 4 + [sph.SUSPENDED] + [sph.FLUID, sph.FLUID, sph.WALL,
                                                         sph.SAND], np.int8)
    vel = np.tile([0.3, 0.2], (len(pos), 1))
    model = SimpleNamespace(state=SimpleNamespace(pos=pos, vel=vel.copy(), kind=kind))
    dt = 0.001
    ap.apply(model, dt)
    got = model.state.vel
    s = ((zone[:, 0] - 0.5) % 1.0) / 0.2
    w = np.sin(np.pi * s) ** 2 * (1.0 - np.exp(-dt / 0.02))
    assert np.sum(got[:5, 0] - 0.3) == pytest.approx(0.0, abs=1e-12)
    assert got[0, 0] < 0.3 < got[3, 0]                   # slower at the bed, faster above
    np.testing.assert_allclose(got[:5, 1], 0.2 * (1.0 - w), rtol=1e-12)
    np.testing.assert_allclose(got[5], vel[5], atol=1e-15)   # the zone's end: no relaxation
    np.testing.assert_array_equal(got[6:], vel[6:])          # outside; wall; sand
    for _ in range(2000):
        ap.apply(model, dt)
    f = ap.shape(zone[:, 1])
    k = got[:5, 0] / f
    np.testing.assert_allclose(k, k.mean(), rtol=1e-5)
    assert k.mean() == pytest.approx(0.3, rel=0.3)
    with pytest.raises(ValueError):
        ApproachProfile(0.5, -0.3, H, 0.0, 0.02, 1.0)
    with pytest.raises(ValueError):
        ApproachProfile(0.5, -0.3, H, z0, 0.0, 1.0)
