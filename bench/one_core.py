"""Imported first by the timing benchmarks: numpy, BLAS and numba on one core each, so a
timing is one core's (set before numpy is imported; a value already in the environment wins)."""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
