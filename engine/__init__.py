"""The motion-analogy engine: pure numpy/scipy/numba, no storage, no orchestration."""

from .errors import EngineError

# Part of every derivation key: bumped whenever the same inputs and parameters can give another
# B' (2: the quality benchmark's defaults, unfit example pairs left out, cleanup on B''s own
# contacts — bench/RESULTS.md; 3: the cleanup moves the root's path with the planted feet and
# leaves its height, "Cleanup that keeps the poses"; 4: example pairs weighted and trusted by
# how well they match the target, engine/relevance.py), so no cached result or derived row of
# the old engine is reused.
ENGINE_VERSION = "4"

__all__ = ["ENGINE_VERSION", "AnalogyConfig", "AnalogyError", "AnalogyResult", "EngineError", "Weights", "analogize"]


def __getattr__(name: str):
    # Lazy, so `import engine` (and the CLI's startup) does not pay for scipy and numba.
    if name == "analogize":
        from .analogy import analogize

        return analogize
    if name == "AnalogyConfig":
        from .config import AnalogyConfig

        return AnalogyConfig
    if name == "AnalogyResult":
        from .diagnostics import AnalogyResult

        return AnalogyResult
    if name == "AnalogyError":
        from .errors import AnalogyError

        return AnalogyError
    if name == "Weights":
        from .model import Weights

        return Weights
    raise AttributeError(f"module 'engine' has no attribute {name!r}")
