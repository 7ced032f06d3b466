"""Test session set-up: the package's thread-runtime defaults (isph_twin/__init__.py) must be
in the environment before numpy is first imported, which test modules do before isph_twin."""

import isph_twin  # noqa: F401  (sets NUMBA_THREADING_LAYER, OMP_WAIT_POLICY, OPENBLAS_NUM_THREADS)

import pytest  # noqa: E402


@pytest.fixture(scope='session')
def still_tank():
    """The shipped hydrostatic tank (0.4 m wide, 0.4 m of water, dx = 1 cm) after 1 s of
    still water: the state the wall-load tests integrate (read it, do not step it)."""
    from isph_twin import params
    from isph_twin.cases import build
    cfg = params.defaults()
    cfg.update({'case': 'hydrostatic', 'solver.dx': 0.01})
    case = build('hydrostatic', params.validate(cfg))
    while case.model.state.t < 1.0:
        case.model.step()
    return case
