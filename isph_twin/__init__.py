"""isph_twin: a stabilised ISPH digital twin of overflow scour, with a ROS 2 front end."""

import os

# Thread runtime defaults, set before numba starts its threading layer (a value the user has
# set wins):
# - numba's OpenMP layer: the workqueue layer aborts when parallel kernels are called from more
#   than one thread (the ROS node runs the solver off the executor thread);
# - passive waiting: spinning OpenMP workers slowed the serial parts of the step (Python, coarse
#   multigrid levels) on these 2-core machines; PASSIVE made the 30k-particle step 25 % faster.
os.environ.setdefault('NUMBA_THREADING_LAYER', 'omp')
os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')
# - single-threaded OpenBLAS: the dense coarse-level inverse of the multigrid (about 120 x 120)
#   took 1 s instead of 50 ms when OpenBLAS threads competed with numba's workers, and made
#   the 2,500-particle twin step 3 times slower. Only effective if numpy is not imported yet.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

__version__ = '0.1.0'
