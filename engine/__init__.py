"""The motion-analogy engine: pure numpy/scipy/numba, no storage, no orchestration."""

ENGINE_VERSION = "1"

__all__ = ["ENGINE_VERSION", "AnalogyConfig", "AnalogyError", "AnalogyResult", "Weights", "analogize"]


def __getattr__(name: str):
    # Lazy, so `import engine` (and the CLI's startup) does not pay for scipy and numba.
    if name in {"AnalogyConfig", "AnalogyError", "AnalogyResult", "analogize"}:
        from . import analogy

        return getattr(analogy, name)
    if name == "Weights":
        from .model import Weights

        return Weights
    raise AttributeError(f"module 'engine' has no attribute {name!r}")
