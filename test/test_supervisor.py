"""Fault supervision (isph_twin.twin.supervisor): injected faults are detected, rolled back and
retried with a smaller step that is restored afterwards; repeated failures end in ERROR with the
last good outputs still served; reset() clears it.

Faults are injected by wrapping the model's ``step`` on the instance (a rollback keeps the model
object, so the injection stays; ``reset()`` builds a new model, so it goes). The set-up is the
field seawall twin (config/seawall_overflow_twin.yaml, 2,200 particles) overflowing.
"""

import math
import os

import numpy as np
import pytest

from isph_twin import params
from isph_twin.core import sph
from isph_twin.core.solver import SimulationDiverged
from isph_twin.twin.supervisor import Supervisor
from isph_twin.twin.twin import Twin

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope='module')
def cfg():
    return params.load_config(os.path.join(ROOT, 'config', 'seawall_overflow_twin.yaml'))


def _inject(tw, action, at, times=1, when=None):
    """Wrap the model's step: on calls number ``at``, ``at + 1`` ... (``times`` of them; or
    whenever ``when(info)`` is true) apply ``action`` after the real step. Returns the call log."""
    model = tw.case.model
    real = model.step
    log = {'calls': 0, 'injected': 0}

    def step(dt=None):
        log['calls'] += 1
        if action == 'raise' and at <= log['calls'] < at + times:
            log['injected'] += 1
            raise SimulationDiverged('non-finite velocity or pressure (injected)',
                                     kind='nonfinite')
        if action == 'exception' and at <= log['calls'] < at + times:
            log['injected'] += 1
            raise FloatingPointError('injected failure inside the step')
        if action == 'kick' and at <= log['calls'] < at + times:
            # a particle flung out in a step too long for it (the adaptive step would shrink
            # to keep it in): the step advects it beyond the bounds and the model's own check
            # raises (the outlet removes outflow only after that check)
            log['injected'] += 1
            model.state.vel[_free_water(tw)[0]] = (1.0e4, 0.0)
            return real(model.dt_max)
        info = real(dt)
        hit = when(info) if when is not None else at <= log['calls'] < at + times
        if not hit:
            return info
        log['injected'] += 1
        st = model.state
        k = free[0] if (free := _free_water(tw)).size else 0
        if action == 'nan':
            st.vel[k, 0] = math.nan
        elif action == 'ppe':
            info.ppe_residual = 1.0
        elif action == 'ppe_warning':
            info.codes += ('ppe_not_converged',)        # the step's own code, not its text
        elif action == 'cfl':
            st.vel[k] = (3.0 * model.h / info.dt, 0.0)
        elif action == 'fast':
            # a flow blowing up: faster than water can move in the box (in the run that
            # found it the adaptive step had shrunk with the speed: no Courant violation)
            st.vel[k] = (1.0e6, 0.0)
        return info

    model.step = step
    return log


def _free_water(tw):
    """Water particles outside the crest inlet's buffer (the inlet sets the buffer's
    velocities after every step)."""
    st = tw.case.state
    return np.nonzero((st.kind == sph.FLUID) & ~tw.case.inlet.in_buffer(st.pos))[0]


@pytest.fixture(scope='module')
def flowing(cfg):
    """A snapshot past the idle start (the overflow ramps up from nothing), with water beyond
    the inlet: every later step calls the model."""
    tw = Twin(cfg)
    while tw.step().idle or _free_water(tw).size < 3:
        pass
    return tw.snapshot()


def _flowing(cfg, snap):
    tw = Twin(cfg)
    tw.restore(snap)
    return tw


def _finite(tw):
    p = tw.particles()
    return bool(np.isfinite(p['pos']).all() and np.isfinite(p['vel']).all()
                and np.isfinite(p['p']).all())


@pytest.mark.parametrize('action, kind', [
    ('raise', 'nonfinite'), ('nan', 'nonfinite'), ('kick', 'out_of_bounds'), ('ppe', 'ppe'),
    ('ppe_warning', 'ppe'), ('cfl', 'cfl'), ('exception', 'exception'), ('fast', 'diverged')])
def test_a_fault_is_rolled_back_retried_with_a_smaller_step_then_the_step_is_restored(
        cfg, flowing, action, kind):
    tw = _flowing(cfg, flowing)
    sup = Supervisor(tw, max_retries=3, dt_factor=0.5, keep_every=1, restore_after=3)
    m = tw.case.model
    orig = (m.dt_max, m.cfl, m.dt_fixed)
    log = _inject(tw, action, at=6)
    good = [sup.step() for _ in range(5)]
    assert all(r.ok for r in good)
    t_good, pos_good = tw.t, tw.particles()['pos']
    r = sup.step()
    assert not r.ok and r.fault.kind == kind and r.state == 'RECOVERING'
    assert r.fault.t == t_good and r.rolled_back_to == t_good
    # back at the last good state exactly, with a smaller step
    assert tw.t == t_good and np.array_equal(tw.particles()['pos'], pos_good)
    assert m.cfl == orig[1] * 0.5 and m.dt_max < orig[0]
    r = sup.step()
    assert r.ok and r.step.dt < good[-1].step.dt
    assert tw.t > t_good
    for _ in range(3):
        r = sup.step()
    assert r.ok and sup.state == 'OK'
    assert (m.dt_max, m.cfl, m.dt_fixed) == orig           # configured values, exactly
    assert log['injected'] == 1
    assert sup.counters[kind] == 1 and sup.totals['faults'] == 1
    assert sup.totals['rollbacks'] == 1 and sup.totals['retries'] == 1
    assert sup.totals['dt_reductions'] == 1 and sup.totals['dt_restores'] == 1
    assert sup.consecutive == 0 and _finite(tw)
    d = sup.diagnostics()
    assert d['state'] == 'OK' and d[f'faults_{kind}'] == 1 and d['last_fault'].startswith(kind)


def test_repeated_failures_end_in_error_with_the_last_good_outputs_served(cfg, flowing):
    tw = _flowing(cfg, flowing)
    sup = Supervisor(tw, max_retries=3, keep_every=2)
    m = tw.case.model
    log = _inject(tw, 'nan', at=5, times=10 ** 6)             # every step from the 5th fails
    for _ in range(4):
        assert sup.step().ok
    t_snap = tw.t                                           # 4 good steps: snapshot here
    good_out = sup.last_good_outputs()
    states = [sup.step().state for _ in range(4)]
    assert states == ['RECOVERING'] * 3 + ['ERROR']
    assert sup.counters['nonfinite'] == 4 and sup.totals['retries'] == 3
    assert m.cfl == pytest.approx(cfg['solver.cfl'] * 0.5 ** 3)
    calls = log['calls']
    for _ in range(3):                                      # ERROR: no more stepping
        r = sup.step()
        assert not r.ok and r.state == 'ERROR' and r.fault is None
    assert log['calls'] == calls
    out = sup.last_good_outputs()
    assert out['t'] == t_snap == good_out['t'] and _finite(tw)
    assert np.array_equal(out['particles']['pos'], good_out['particles']['pos'])
    assert out['scour'] == good_out['scour']
    assert np.array_equal(out['bed'][1], good_out['bed'][1])
    assert sup.diagnostics()['state'] == 'ERROR'
    sup.reset()                                              # new model: no injection
    assert sup.state == 'OK' and tw.t == 0.0 and tw.steps == 0 and sup.consecutive == 0
    m2 = tw.case.model
    assert (m2.dt_max, m2.cfl) == (cfg['solver.dt_max'], cfg['solver.cfl'])
    assert all(sup.step().ok for _ in range(3))
    assert sup.totals['errors'] == 1 and sup.totals['resets'] == 1


def test_a_step_size_dependent_instability_settles_at_a_smaller_step(cfg, flowing):
    """A fault whenever the (fixed) dt exceeds a threshold, as a real instability would: the
    supervisor halves the step, restores it after restore_after good steps, fails again, and
    waits twice as long before the next restoration; the run keeps going, always finite."""
    tw = _flowing(dict(cfg, **{'solver.dt': 0.01}), flowing)
    sup = Supervisor(tw, max_retries=3, restore_after=2)
    m = tw.case.model
    _inject(tw, 'nan', at=0, when=lambda info: info.dt > 0.006)
    faults, dts = [], set()
    for k in range(40):
        r = sup.step()
        if r.fault is not None:
            faults.append(k)
        else:
            dts.add(r.step.dt)
    assert sup.state != 'ERROR' and _finite(tw)
    assert dts == {0.005}                                   # every good step at half the dt
    assert faults[:4] == [0, 3, 8, 17]                      # restored after 2, 4, 8 good steps
    assert sup.totals['dt_restores'] == len(faults) - 1
    assert sup.consecutive == 0 and m.dt_fixed == 0.005


def test_a_rollback_keeps_the_newest_input(cfg, flowing):
    tw = _flowing(cfg, flowing)
    n0 = tw.steps
    sup = Supervisor(tw, keep_every=4)
    _inject(tw, 'raise', at=6)
    sup.set_water_level(7.8)
    for _ in range(5):
        assert sup.step().ok
    t5 = tw.t
    sup.set_water_level(8.4)
    r = sup.step()
    assert r.fault is not None and tw.t == r.rolled_back_to < t5 and tw.steps == n0 + 4
    assert tw.drive_value() == 8.4                          # not the snapshot's 7.8
    with pytest.raises(ValueError):
        sup.set_water_level(float('nan'))
    assert tw.drive_value() == 8.4


def test_bad_settings_are_refused(cfg):
    tw = Twin(cfg)
    for kw in (dict(dt_factor=1.0), dict(dt_factor=0.0), dict(max_retries=-1),
               dict(keep_every=0), dict(restore_after=0), dict(cfl_limit=0.0),
               dict(speed_factor=0.5),
               dict(ppe_factor=0.5)):
        with pytest.raises(ValueError):
            Supervisor(tw, **kw)
