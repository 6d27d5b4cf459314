"""Which per-target failures are remembered: only the engine's verdict on its inputs
(``engine.EngineError``) is cached under the derivation key and reported as "failed before" by
later runs; any other failure (a worker out of memory, a bug) fails the target for this run
only, and the batch goes on."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from catalogs import ELDERLY

from catalog import Catalog
from catalog.enrich import compute_batch, failure_is_permanent, prepare
from catalog.ingest import ingest
from catalog.recipe_parse import parse_recipe
from catalog.runs import FAILED_BEFORE, RunSummary
from engine.align import AlignmentError
from engine.bvh import read_bvh
from engine.bvh_write import write_bvh
from engine.contacts import FootError
from engine.motion import Motion, SkeletonMismatch

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"
RECIPE_DICT = ELDERLY
RECIPE = parse_recipe(RECIPE_DICT, "test")
LONG_COPIES = 60  # the 68-frame run, 60 times over: 4,080 frames, a few tens of MiB of engine work


@pytest.fixture(scope="module")
def cat(tmp_path_factory) -> Catalog:
    tmp = tmp_path_factory.mktemp("failures")
    src = tmp / "src"
    src.mkdir()
    for n in ("walk_normal_001", "walk_elderly_001", "run_normal_001"):
        shutil.copy(BANDAI / f"dataset-2_{n}.bvh", src / f"dataset-2_{n}.bvh")
    run = read_bvh(BANDAI / "dataset-2_run_normal_001.bvh")
    long = Motion(run.skeleton, np.concatenate([run.channels] * LONG_COPIES), run.frame_time)
    write_bvh(long, src / "dataset-2_run_normal_009.bvh")
    c = Catalog.create(tmp / "cat")
    assert ingest(c, [src], workers=1).ok
    assert ingest(c, [ROOT / "data_samples" / "cmu"], tags=["style:normal"], workers=1).ok  # another skeleton
    return c


def _id(cat: Catalog, stem_end: str) -> str:
    df = cat.frame()
    return df[df["source"].str.endswith(stem_end)]["clip_id"].iloc[0]


def test_an_engine_failure_is_cached_and_failed_before_next_run(cat):
    cmu = next(r["clip_id"] for r in cat.table().to_pylist() if "/cmu/" in r["source"])
    the_plan = prepare(cat, RECIPE)
    (job,) = [j for j in the_plan.todo if j.target == cmu]
    (o,) = compute_batch(cat.root, RECIPE, the_plan.pair_ids(), [job])
    assert o.status == "failed" and "skeletons do not match" in o.error
    assert cat.results().failure(job.key) == o.error
    again = prepare(Catalog(cat.root), RECIPE)
    assert again.known_failures == {cmu: o.error} and cmu not in [j.target for j in again.todo]
    summary = RunSummary.planned(again, run_id=None)
    (row,) = [r for r in summary.rows if r.target == cmu]
    assert row.status == FAILED_BEFORE and row.reason == o.error and row.name == "131_01"
    assert summary.failures == [{"target": cmu, "reason": o.error, "known": True}] and summary.failed == 1
    assert cmu in [j.target for j in prepare(Catalog(cat.root), RECIPE, retry_failed=True).todo]


# A worker that runs out of memory in the engine: a real MemoryError (numpy's), from an address
# space limited to what the process uses after a first batch (numba compiled, examples read)
# plus 20 MiB, too little for the long target's engine work but enough to read it.
OUT_OF_MEMORY = textwrap.dedent(
    """
    import json, resource, sys
    from catalog import Catalog
    from catalog.enrich import compute_batch, prepare
    from catalog.recipe_parse import parse_recipe

    recipe = parse_recipe(json.loads(sys.argv[2]), "test")
    cat = Catalog(sys.argv[1])
    plan = prepare(cat, recipe)
    short = [j for j in plan.todo if j.target == sys.argv[4]]
    long = [j for j in plan.todo if j.target == sys.argv[3]]
    assert [o.status for o in compute_batch(cat.root, recipe, plan.pair_ids(), short)] == ["computed"]
    vm = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmSize:")) * 1024
    resource.setrlimit(resource.RLIMIT_AS, (vm + 20 * 2**20, resource.getrlimit(resource.RLIMIT_AS)[1]))
    out = compute_batch(cat.root, recipe, plan.pair_ids(), long + short)
    print(json.dumps([[o.status, o.error] for o in out]))
    """
)


def test_a_failure_outside_the_engine_is_not_cached(cat, tmp_path):
    long, short = _id(cat, "run_normal_009.bvh"), _id(cat, "run_normal_001.bvh")
    script = tmp_path / "oom.py"
    script.write_text(OUT_OF_MEMORY)
    p = subprocess.run(
        [sys.executable, str(script), str(cat.root), json.dumps(RECIPE_DICT), long, short],
        cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    (failed, reason), (status, _) = json.loads(p.stdout.strip().splitlines()[-1])
    assert failed == "failed" and reason.startswith("Unable to allocate")
    assert status == "cached"  # the batch went on past the failed target
    again = prepare(Catalog(cat.root), RECIPE)
    (job,) = [j for j in again.todo if j.target == long]  # to do again, not "failed before"
    assert long not in again.known_failures and Catalog(cat.root).results().failure(job.key) is None


def test_only_the_engines_verdicts_are_permanent():
    """The classification itself, on real exception instances: the engine's errors (and a B'
    the catalog refuses) are remembered; a bug or a resource failure is not."""
    from catalog import CatalogError

    assert failure_is_permanent(SkeletonMismatch("skeletons do not match"))
    assert failure_is_permanent(AlignmentError("cannot align lengths 273 and 1"))
    assert failure_is_permanent(FootError("no foot joints found by name"))
    assert failure_is_permanent(CatalogError("B' of c1: channels hold values beyond ±1e+06"))
    for e in (ValueError("operands could not be broadcast"), MemoryError(), KeyError("x"), ZeroDivisionError()):
        assert not failure_is_permanent(e)
