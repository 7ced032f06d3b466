"""The one-thread copies of the parallel passes (solver.serial_below) give bit-for-bit the
results of the parallel ones: every parallel loop of the step is a gather."""

import numpy as np

from isph_twin import cases
from isph_twin import params
from isph_twin.core import sph
from isph_twin.core.serial import serial_namespace


def _run(serial_below, steps=6):
    cfg = {**params.defaults(), 'case': 'dam_break', 'solver.dx': 0.004,
           'solver.serial_below': serial_below}
    case = cases.build('dam_break', cfg)
    model = case.model
    used = []
    for _ in range(steps):
        used.append(model.kernels is sph.SERIAL)
        model.step()
    st = model.state
    return used, st


def test_serial_and_parallel_steps_agree_bit_for_bit():
    used_s, a = _run(10 ** 9)
    used_p, b = _run(0)
    assert all(used_s) and not any(used_p)
    assert a.n == b.n > 500
    for name in ('pos', 'vel', 'p', 'rho'):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_serial_namespace_has_every_kernel_without_parallel():
    ns = vars(sph.SERIAL)
    for name, obj in vars(sph).items():
        if hasattr(obj, 'targetoptions') and obj.targetoptions.get('parallel'):
            assert name in ns and not ns[name].targetoptions.get('parallel'), name
            assert ns[name].py_func.__code__.co_code == obj.py_func.__code__.co_code
    assert not serial_namespace(np).__dict__          # no numba functions there
