"""Shared fixtures: the committed sample clips and, where present, the full developer set;
``procs``, the real processes a test starts (``subprocs.py``)."""

from __future__ import annotations

import sys
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "data_samples"
SHARED = ROOT.parent / "shared" / "data_samples_src"
sys.path.insert(0, str(ROOT / "bench"))  # bench/quadruples.py: the scored quadruples


@cache
def _load(path: Path):
    from engine.bvh import read_bvh

    return read_bvh(path)


@pytest.fixture(scope="session")
def clip():
    """clip("walk_normal_001") -> the Bandai sample Motion (read once per session)."""

    def get(label: str):
        return _load(SAMPLES / "bandai" / f"dataset-2_{label}.bvh")

    return get


@pytest.fixture(scope="session")
def cmu_clip():
    return _load(SAMPLES / "cmu" / "131_01.bvh")


@pytest.fixture
def procs(tmp_path):
    """A :class:`subprocs.Procs` logging to ``tmp_path``; every process it started is ended after."""
    from subprocs import Procs

    ps = Procs(tmp_path)
    try:
        yield ps
    finally:
        ps.close()
