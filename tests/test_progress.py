"""Progress in a log (``mana.progress.LogLines``, what enrich and nightly print when stderr is
not a terminal): a line at the start, at each tenth of the targets, at least every 30 s while
targets get done, and at the end; never a line per target, never one with nothing new."""

from __future__ import annotations

import io

from mana.progress import EVERY_S, LogLines


def _feed(calls: list[tuple[float, int, int, str]]) -> list[str]:
    """The lines for progress calls (time in s, done, total, recipe), as a flow makes them."""
    out, now = io.StringIO(), [0.0]
    lines = LogLines(out, clock=lambda: now[0])
    for t, done, total, recipe in calls:
        now[0] = t
        lines(done, total, recipe)
    return out.getvalue().splitlines()


def test_a_line_per_tenth_not_per_target():
    # 144 targets in batches of 3, a batch a second: 48 calls after the start.
    got = _feed([(0.0, 0, 144, "r")] + [(k / 3, k, 144, "r") for k in range(3, 145, 3)])
    done = [int(ln.split()[-1].split("/")[0]) for ln in got]
    assert got[0] == "enrich r 0/144" and got[-1] == "enrich r 144/144"
    assert len(got) == 11  # the start, then one at each tenth (the last tenth is the end)
    assert [d * 10 // 144 for d in done] == list(range(11))  # each line a new tenth
    assert all(ln.startswith("enrich r ") for ln in got)


def test_a_slow_run_says_it_moves_every_30_s():
    # 1,000 targets, one every 10 s: a tenth takes 1,000 s, so the 30 s rule prints between.
    calls = [(0.0, 0, 1000, "slow")] + [(10.0 * k, k, 1000, "slow") for k in range(1, 31)]
    got = _feed(calls)
    assert got == ["enrich slow 0/1000", "enrich slow 3/1000", "enrich slow 6/1000", "enrich slow 9/1000",
                   "enrich slow 12/1000", "enrich slow 15/1000", "enrich slow 18/1000", "enrich slow 21/1000",
                   "enrich slow 24/1000", "enrich slow 27/1000", "enrich slow 30/1000"]  # fmt: skip
    assert EVERY_S == 30.0
    # Nothing new done: no line, however long it waits.
    assert _feed([(0.0, 0, 10, "x"), (100.0, 0, 10, "x"), (500.0, 0, 10, "x")]) == ["enrich x 0/10"]


def test_each_recipe_of_a_nightly_run_counts_alone():
    got = _feed([(0, 0, 2, "a"), (1, 1, 2, "a"), (2, 2, 2, "a"), (3, 0, 1, "b"), (4, 1, 1, "b")])
    assert got == ["enrich a 0/2", "enrich a 1/2", "enrich a 2/2", "enrich b 0/1", "enrich b 1/1"]
    # The one-target run a test makes (tests/test_cli_habits.py): its start and its end.
    assert _feed([(0, 0, 1, "one"), (50, 1, 1, "one")]) == ["enrich one 0/1", "enrich one 1/1"]
