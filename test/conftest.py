"""Test session set-up: the package's thread-runtime defaults (isph_twin/__init__.py) must be
in the environment before numpy is first imported, which test modules do before isph_twin."""

import isph_twin  # noqa: F401  (sets NUMBA_THREADING_LAYER, OMP_WAIT_POLICY, OPENBLAS_NUM_THREADS)
