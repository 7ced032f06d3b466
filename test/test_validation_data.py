"""The measured reference data shipped as package data (isph_twin/data/)."""

import numpy as np
import pytest

from isph_twin.cases import validation_data


@pytest.mark.parametrize('name', validation_data.names('surge_front'))
def test_load_returns_increasing_front_positions(name):
    T, Z = validation_data.load(name)
    assert T.shape == Z.shape
    assert T.size >= 9
    assert np.all(np.diff(T) > 0)
    assert np.all(np.diff(Z) > 0)
    assert 0.0 <= T[0] < 1.0
    assert 0.99 <= Z[0] < 1.3


def test_load_accepts_file_names_and_keeps_the_numbers():
    T, Z = validation_data.load('martin_moyce1952_n2_2_a2.25in.txt')
    assert (T[0], Z[0]) == (0.832, 1.217)
    assert (T[-1], Z[-1]) == (9.237, 13.970)
    T2, Z2 = validation_data.load('martin_moyce1952_n2_2_a2.25in')
    assert np.array_equal(T, T2) and np.array_equal(Z, Z2)


def test_unknown_name():
    with pytest.raises(KeyError):
        validation_data.load('no_such_data')


def test_mao_pipeline_scour_series():
    t, s = validation_data.load('mao1986')
    assert t.size == 42 and validation_data.names('pipeline_scour') == ['mao1986']
    assert (t[0], s[0]) == (0.1696, 3.6573e-3) and (t[-1], s[-1]) == (48.5851, 0.9116)
    assert 0.0 < t.min() and t.max() < 50.0
    assert 0.90 < s[t > 36.0].mean() < 0.92           # the plateau the README names
    assert np.all(np.diff(s[t < 30.0]) > 0.0)          # S/D grows until the plateau
