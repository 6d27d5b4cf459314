"""Progress written to a log (stderr not a terminal): a line now and then, not a bar.

A run of 144 targets in a CI log or under nohup should show that it moves, without a line per
target: one line as each recipe starts, one each time another tenth of its targets is done, one
when 30 s have passed since the last line with something new done, and one at the end.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

STEP = 0.1  # a line each time another tenth is done
EVERY_S = 30.0  # and at least this often while targets get done


class LogLines:
    """A progress listener ``(done, total, recipe)`` that prints ``enrich RECIPE done/total``
    lines to ``stream`` (stderr by default) at the start, every ``STEP`` of the total, at least
    every ``EVERY_S`` seconds of progress, and at the end. ``clock``: seconds, monotonic."""

    def __init__(self, stream: TextIO | None = None, clock: Callable[[], float] = time.monotonic):
        self.stream, self.clock = stream, clock
        # Per recipe (a nightly run has several): the tenth and the count last printed, and when.
        self._last: dict[str, tuple[int, int, float]] = {}

    def __call__(self, done: int, total: int, recipe: str) -> None:
        now, last = self.clock(), self._last.get(recipe)
        tenth = int(done * round(1 / STEP) // max(total, 1))
        if last is not None and done == last[1]:
            return  # nothing new done since the last line
        edge = last is None or done == 0 or done >= total  # a start or an end
        if not (edge or tenth > last[0] or now - last[2] >= EVERY_S):
            return
        self._last[recipe] = (tenth, done, now)
        print(f"enrich {recipe} {done}/{total}", file=self.stream or sys.stderr, flush=True)
