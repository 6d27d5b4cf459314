"""Wall time per named stage of a computation, for diagnostics (never for results)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager


class StageTimer:
    """Milliseconds spent in each named stage; a stage entered twice adds up.

    >>> timer = StageTimer()
    >>> with timer("represent"):
    ...     pass
    >>> sorted(timer.ms)
    ['represent']
    """

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.ms[name] = self.ms.get(name, 0.0) + (time.perf_counter() - t0) * 1e3

    def add(self, ms: dict[str, float]) -> None:
        """Add another timer's stages (milliseconds) to these."""
        for k, v in ms.items():
            self.ms[k] = self.ms.get(k, 0.0) + v
