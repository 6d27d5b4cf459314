"""The motion-analogy engine: pure numpy/scipy/numba, no storage, no orchestration."""

ENGINE_VERSION = "1"
