"""The one forcing series (isph_twin.twin.forcing): a recorded window and a live stream are the
same object; the input check applies nothing."""

import math

import numpy as np
import pytest

from isph_twin.twin.forcing import check_input
from isph_twin.twin.forcing import ForcingSeries
from isph_twin.twin.forcing import NS_PER_S


class _Case:
    """The part of a case a series drives."""

    def __init__(self, kind):
        self.forcing_kind = kind
        self.set = []

    def set_inflow(self, vx, vy, vz):
        self.set.append(('inflow', vx, vy, vz))

    def set_water_level(self, z):
        self.set.append(('water_level', z))


def test_record_drops_non_finite_interpolates_holds_and_describes():
    t = [0.0, 1.0, float('nan'), 3.0]
    z = [1.0, 2.0, 5.0, float('inf')]
    f = ForcingSeries.from_record('water_level', t, z, source='bag', info={'topic': '/wl'})
    assert len(f) == 2 and f.dropped == 2
    assert f.value_at(-1.0) == 1.0 and f.value_at(0.25) == pytest.approx(1.25)
    assert f.value_at(7.0) == 2.0
    d = f.describe()
    assert d == {'kind': 'water_level', 'samples': 2, 'factor': 1.0, 't_first': 0.0,
                 't_last': 1.0, 'dropped_non_finite': 2, 'source': 'bag', 'topic': '/wl'}
    inflow = ForcingSeries.from_record('inflow', [0.0, 2.0], [[0, 0, -1], [0, 0, -3]])
    assert inflow.value_at(1.0) == pytest.approx((0.0, 0.0, -2.0))
    with pytest.raises(ValueError, match='backwards'):
        ForcingSeries.from_record('water_level', [1.0, 0.0], [0.0, 0.0])
    with pytest.raises(ValueError, match='no finite'):
        ForcingSeries.from_record('water_level', [0.0], [math.nan])
    with pytest.raises(ValueError, match='as many'):
        ForcingSeries.from_record('water_level', [0.0, 1.0], [0.0])


def test_recorded_and_live_series_agree():
    """The same samples added one by one on an input axis (origin t0) give the same values at
    model time t as the recorded window."""
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.01, 0.5, 40))
    z = rng.uniform(-2.0, 8.0, 40)
    rec = ForcingSeries.from_record('water_level', t, z)
    t0 = 1_700_000_000 * NS_PER_S
    live = ForcingSeries('water_level', t0_ns=t0)
    for ti, zi in zip(t, z):
        live.add(t0 + int(round(ti * NS_PER_S)), (zi,))
    for q in rng.uniform(-1.0, t[-1] + 1.0, 200):
        assert live.value_at(q) == pytest.approx(rec.value_at(q), abs=1e-9)
        assert rec.value_at(q) == pytest.approx(float(np.interp(q, t, z)), abs=1e-6)


def test_apply_checks_and_sets_only_the_driving_kind():
    case = _Case('water_level')
    f = ForcingSeries.from_record('water_level', [0.0, 1.0], [1.0, 3.0])
    f.apply(case, 0.5)
    assert case.set == [('water_level', pytest.approx(2.0))]
    ForcingSeries.from_record('inflow', [0.0], [[0.0, 0.0, -1.0]]).apply(case, 0.5)
    assert len(case.set) == 1                       # not the driving kind: nothing
    ForcingSeries('water_level').apply(case, 0.5)  # no samples: nothing
    assert len(case.set) == 1
    bad = ForcingSeries.from_record('water_level', [0.0], [150.0])
    with pytest.raises(ValueError, match='outside'):
        bad.apply(case, 0.0)
    assert len(case.set) == 1


@pytest.mark.parametrize('kind, values, match', [
    ('water_level', (float('nan'),), 'finite'),
    ('water_level', (True,), 'finite'),
    ('water_level', ('1.0',), 'finite'),
    ('water_level', (10 ** 400,), 'finite'),
    ('water_level', (100.5,), 'outside'),
    ('water_level', (1.0, 2.0), 'component'),
    ('inflow', (0.0, 0.0), 'component'),
    ('inflow', (0.0, float('inf'), 0.0), 'finite'),
    ('tide', (0.0,), 'kind'),
])
def test_check_input_refuses_with_a_reason(kind, values, match):
    with pytest.raises(ValueError, match=match):
        check_input(kind, values)


def test_check_input_returns_floats():
    assert check_input('inflow', (0, 0, -1)) == (0.0, 0.0, -1.0)
    assert check_input('water_level', (np.float64(-99.0),)) == (-99.0,)


def test_factor_scales_every_value_read_and_keeps_the_samples():
    """forcing.factor: the level (or inflow) that drives the case is the sample times the
    factor, interpolated or held; the samples as recorded stay (newest, describe)."""
    f = ForcingSeries.from_record('water_level', [0.0, 2.0], [6.0, 8.0], factor=1.5)
    assert f.value_at(1.0) == pytest.approx(10.5) and f.value_at(5.0) == pytest.approx(12.0)
    assert f.newest[1] == (8.0,) and f.describe()['factor'] == 1.5
    case = _Case('water_level')
    f.apply(case, -1.0)
    assert case.set == [('water_level', pytest.approx(9.0))]
    live = ForcingSeries('inflow', maxlen=4, factor=0.5)
    live.add(0, (0.0, 0.0, -2.0))
    assert live.at(0) == pytest.approx((0.0, 0.0, -1.0))
    for bad in (0.0, -1.0, float('nan')):
        with pytest.raises(ValueError, match='factor'):
            ForcingSeries('water_level', factor=bad)
