"""One-thread copies of the parallel numba kernels, for small particle counts.

A ``parallel=True`` kernel starts (or wakes) numba's thread team and meets a barrier on every
call. At a few thousand particles that costs more than the work it splits (the twin's passes
take 10-600 us each), and on a machine whose cores are shared it is far worse: a pass whose
second thread is descheduled waits for it (measured on the 2-core machine under load, seawall
twin, 2,334 particles: ``max_speed`` 185 us with 2 threads against 15 us on one).

:func:`serial_variant` compiles the same Python function without ``parallel``, so ``prange``
runs as ``range``. Every such loop of the core is a gather (each iteration writes its own rows,
reductions are integer counts or maxima), so the serial copy gives bit-for-bit the same results.
The copy is cached under its own name (numba's cache index does not tell the two compilations
of one function apart).
"""

import types

import numba as nb


def serial_variant(kernel):
    """A one-thread numba dispatcher of the Python function behind the parallel dispatcher
    ``kernel`` (name: the kernel's + ``_serial``, cached)."""
    py = kernel.py_func
    code = py.__code__.replace(co_name=py.__name__ + '_serial',
                               co_qualname=py.__qualname__ + '_serial')
    f = types.FunctionType(code, py.__globals__, code.co_name, py.__defaults__, py.__closure__)
    f.__doc__ = py.__doc__
    f.__module__ = py.__module__
    f.__kwdefaults__ = py.__kwdefaults__
    opts = {k: v for k, v in kernel.targetoptions.items() if k not in ('parallel', 'nopython')}
    return nb.njit(cache=True, **opts)(f)


def serial_namespace(module):
    """A namespace with a :func:`serial_variant` of every parallel kernel of ``module`` and
    the module's other numba functions as they are (same names)."""
    out = {}
    for name, obj in vars(module).items():
        if isinstance(obj, nb.core.registry.CPUDispatcher):
            if obj.targetoptions.get('parallel'):
                out[name] = serial_variant(obj)
            else:
                out[name] = obj
    return types.SimpleNamespace(**out)
