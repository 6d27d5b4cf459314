"""Catalogs the tests build from the sample clips: a few named clips, or many targets
(perturbed copies) for the tests of real runs; and the recipe most of them run."""

from __future__ import annotations

import shutil
from pathlib import Path

from catalog.ingest import ingest
from catalog.store import Catalog
from engine.bvh import read_bvh
from engine.bvh_write import write_bvh
from engine.motion import Motion

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"
RECIPE = ROOT / "recipes" / "style-elderly.toml"  # targets style:normal clips that are not walks
TARGET_CLIPS = ["run_normal", "wave-right-hand_normal", "raise-up-left-hand_normal",
                "raise-up-right-hand_normal", "walk-turn-left_normal"]  # fmt: skip
COPIES = 6  # perturbed copies of each: with the originals, 35 targets of RECIPE
N_TARGETS = len(TARGET_CLIPS) * (COPIES + 1)
N_SAMPLES = 22  # BVH files in data_samples/bandai
# Walk normal -> elderly onto every normal clip that is not a walk.
ELDERLY = {
    "name": "elderly",
    "examples": {"a": ["content:walk", "style:normal"], "a_prime": ["content:walk", "style:elderly"]},
    "targets": {"tags": ["style:normal"], "exclude": ["content:walk"]},
    "output": {"set_tags": ["style:elderly"]},
}


def sample_catalog(root: Path, labels: list[str] | tuple[str, ...]) -> Catalog:
    """``root/cat``: a new catalog of the sample clips ``labels`` ("walk_normal_001"), ingested
    from copies in ``root/src``."""
    src = root / "src"
    src.mkdir()
    for label in labels:
        shutil.copy(BANDAI / f"dataset-2_{label}.bvh", src)
    cat = Catalog.create(root / "cat")
    report = ingest(cat, [src], workers=1)
    assert report.ok and len(report.added) == len(labels), report
    return cat


def perturbed(label: str, k: int) -> Motion:
    """The sample clip ``label`` made distinct (its digest differs) by a small change ``k``."""
    m = read_bvh(BANDAI / f"dataset-2_{label}.bvh")
    ch = m.channels.copy()
    ch[0, 0] += (k + 1) * 1e-3  # root X of frame 0
    ch[:, -1] += (k + 1) * 0.05  # the last rotation channel, every frame
    return Motion(m.skeleton, ch, m.frame_time, m.name)


def crowded_catalog(base: Path) -> Path:
    """``base/catalog``: the sample clips plus COPIES perturbed copies (takes 101..) of each of
    TARGET_CLIPS. File names follow the Bandai scheme, so ingest tags the copies too."""
    src = base / "src"
    shutil.copytree(BANDAI, src / "bandai")
    for k in range(COPIES):
        sub = src / f"k{k:02d}"
        sub.mkdir()
        for label in TARGET_CLIPS:
            write_bvh(perturbed(f"{label}_001", k), sub / f"dataset-2_{label}_{101 + k}.bvh")
    cat = base / "catalog"
    report = ingest(Catalog.create(cat), [src], workers=1)
    assert report.failed == [] and len(report.added) == N_SAMPLES + COPIES * len(TARGET_CLIPS)
    return cat


def copy_catalog(base: Path, dest: Path) -> Path:
    """A copy of catalog ``base`` at ``dest``, without Prefect's state or the lock."""
    shutil.copytree(base, dest, ignore=shutil.ignore_patterns(".prefect*", "lock"))
    return dest
