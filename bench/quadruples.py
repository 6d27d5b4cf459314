"""Real analogy quadruples in data_samples/ whose B' was captured (SOURCES.md's suggestions).

Shared by the weight tuning, the benchmarks and the real-data test, so all three score the
same cases the same way (engine.metrics.pose_distance). The full benchmark is bench/quality.py.
"""

from __future__ import annotations

from pathlib import Path

SAMPLES = Path(__file__).resolve().parents[1] / "data_samples" / "bandai"

# (A, A', B, captured truth for B'), without the "dataset-2_" prefix and ".bvh" suffix.
QUADRUPLES = [
    ("walk_normal_001", "walk_masculine_001", "run_normal_001", "run_masculine_001"),
    ("walk_normal_001", "walk_elderly_001", "run_normal_001", "run_elderly_001"),
    ("walk_normal_001", "walk_masculine_001", "walk-turn-left_normal_001", "walk-turn-left_masculine_001"),
    ("walk_normal_001", "walk_exhausted_001", "wave-right-hand_normal_001", "wave-right-hand_exhausted_001"),
    ("walk_active_001", "walk_elderly_001", "run_active_001", "run_elderly_001"),
    ("walk_youthful_001", "walk_feminine_001", "run_youthful_001", "run_feminine_001"),
    (
        "raise-up-right-hand_normal_001",
        "raise-up-left-hand_normal_001",
        "raise-up-right-hand_elderly_001",
        "raise-up-left-hand_elderly_001",
    ),
]


def sample_path(label: str) -> Path:
    return SAMPLES / f"dataset-2_{label}.bvh"
