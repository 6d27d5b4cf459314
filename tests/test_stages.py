"""The stage timer (engine/stages.py) that fills ``Diagnostics.stage_ms``."""

from __future__ import annotations

import time

import pytest

from engine.stages import StageTimer


def test_stages_add_up_in_milliseconds_and_count_a_failed_stage():
    timer = StageTimer()
    with timer("a"):
        time.sleep(0.01)
    with timer("b"):
        pass
    with timer("a"):
        time.sleep(0.01)
    with pytest.raises(RuntimeError), timer("c"):
        raise RuntimeError("stage failed")
    assert list(timer.ms) == ["a", "b", "c"]  # in the order first entered: the CLI prints them so
    assert timer.ms["a"] >= 20.0 > timer.ms["b"]
    other = StageTimer()
    with other("b"):
        time.sleep(0.005)
    before = timer.ms["b"]
    timer.add(other.ms | {"d": 1.5})
    assert timer.ms["b"] == before + other.ms["b"] and timer.ms["d"] == 1.5
