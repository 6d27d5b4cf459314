"""Run records (``catalog.runs.RunSummary`` in ``CAT/runs/``): what a run did round-trips
through its record, and a record written before records had a schema version (version 1)
still reads the same in ``mana report``, ``mana runs`` and fsck."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from catalogs import sample_catalog
from cli_json import json_rows

from catalog import Catalog, CatalogError
from catalog.fsck import fsck
from catalog.runfolders import RunFolders
from catalog.runs import SCHEMA_VERSION, ExcludedPair, RunRow, RunSummary, find_run, load_run, save_run

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"


@pytest.fixture(scope="module")
def cat(tmp_path_factory) -> Catalog:
    labels = ("walk_normal_001", "walk_elderly_001", "run_normal_001", "wave-right-hand_normal_001")
    c = sample_catalog(tmp_path_factory.mktemp("runs"), labels)
    return c


def _ids(cat: Catalog) -> dict[str, str]:
    return {Path(r["source"]).stem.removeprefix("dataset-2_"): r["clip_id"] for r in cat.table().to_pylist()}


def _mana(*args) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "mana.cli", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)


def test_a_summary_round_trips_through_its_record(cat):
    ids = _ids(cat)
    pair = [ids["walk_normal_001"], ids["walk_elderly_001"]]
    s = RunSummary(recipe="elderly", run_id="0123abcd" * 4, examples=[pair])
    s.rows = [
        RunRow(ids["run_normal_001"], "computed", "dataset-2_run_normal_001", b_prime="c" * 17, fit_residual=0.25),
        RunRow(ids["wave-right-hand_normal_001"], "failed before", "wave", reason="skeletons do not match"),
    ]
    s.excluded_pairs = [ExcludedPair(0, ids["walk_normal_001"], ids["walk_elderly_001"], 1, "pair 0 excluded")]
    s.start(pid=123, host="elsewhere")
    s.finish()
    path = save_run(cat, s)
    assert path.parent == RunFolders(cat.root).runs_dir and path.name == f"{s.run_id}.json"
    record = json.loads(path.read_text())
    assert record["schema_version"] == SCHEMA_VERSION
    assert (record["computed"], record["cached"], record["skipped"], record["failed"]) == (1, 0, 0, 1)
    assert record["clips"] == ["c" * 17] and record["failures"][0]["known"] is True
    back = load_run(path)
    assert back == s and back.computed == 1 and back.failures == s.failures
    assert find_run(cat, s.run_id[:8]).rows[0].name == "dataset-2_run_normal_001"
    # Saved again after more rows (as after each batch): each row's line is made once, and the
    # record is what the summary is now, whatever was written before.
    s.rows.append(RunRow("e" * 17, "failed", "another", reason="no alignment"))
    s.rows[0] = RunRow(ids["run_normal_001"], "cached", "run", b_prime="d" * 17)
    again = load_run(save_run(cat, s))
    assert again == s and [r.status for r in again.rows] == ["cached", "failed before", "failed"]
    assert json.loads(path.read_text())["clips"] == ["d" * 17]
    with pytest.raises(AttributeError):
        s.rows[0].status = "computed"  # a row says what happened: frozen
    path.unlink()


def test_a_record_without_a_schema_version_still_reads(cat, tmp_path):
    ids = _ids(cat)
    run_id = "9f8e7d6c5b4a39281706f5e4d3c2b1a0"
    # As the enrich flow wrote it before records were typed: no schema_version, no row names.
    old = {
        "recipe": "elderly",
        "run_id": run_id,
        "run_name": "elderly 2026-12-14 02:00",
        "recipe_params": {"name": "elderly", "description": "", "set_tags": ["style:elderly"], "w_a": 8.0},
        "examples": [[ids["walk_normal_001"], ids["walk_elderly_001"]]],
        "targets": 2,
        "task_runner": "ThreadPoolTaskRunner",
        "computed": 0,
        "cached": 0,
        "skipped": 0,
        "failed": 2,
        "failures": [
            {"target": ids["run_normal_001"], "reason": "skeletons do not match", "known": True},
            {"target": ids["wave-right-hand_normal_001"], "reason": "cannot read from shard"},
        ],
        "clips": [],
        "excluded_pairs": [],
        "rows": [
            {"target": ids["run_normal_001"], "status": "failed before", "reason": "skeletons do not match"},
            {
                "target": ids["wave-right-hand_normal_001"],
                "b_prime": None,
                "status": "failed",
                "tags": ["content:run"],
                "fit_residual": None,
                "length_ratio": None,
                "foot_slide_after": None,
                "cleanup_max_joint_change": None,
                "excluded_pairs": None,
                "verdict": None,
                "reason": "cannot read from shard",
            },
        ],
        "prefect": {"api": "temporary", "profile": None, "home": "/x"},
        "status": "completed",
        "started_at": "2026-12-14T02:00:00+00:00",
        "finished_at": "2026-12-14T02:01:00+00:00",
        "pid": 1,
        "host": "elsewhere",
        "report": None,
    }
    RunFolders(cat.root).runs_dir.mkdir(exist_ok=True)
    (RunFolders(cat.root).runs_dir / f"{run_id}.json").write_text(json.dumps(old))
    try:
        run = find_run(cat, run_id[:8])
        assert (run.computed, run.failed, run.targets) == (0, 2, 2) and run.failures == old["failures"]
        assert [r.name for r in run.rows] == ["", ""] and run.rows[1].tags == ["content:run"]
        out = tmp_path / "old.html"
        p = _mana("report", "--catalog", cat.root, "--run", run_id[:8], "-o", out)
        assert p.returncode == 0, p.stderr
        html = (out / "index.html").read_text()  # the report is a folder
        assert ids["run_normal_001"] in html and "failed: cannot read from shard" in html
        p = _mana("runs", "--catalog", cat.root, "--format", "json")
        assert p.returncode == 0, p.stderr
        (listed,) = json_rows(p.stdout)
        assert listed["run_id"] == run_id
        assert (listed["failed"], listed["status"], listed["alive"]) == (2, "completed", None)
        assert fsck(Catalog(cat.root)).problems == []
    finally:
        (RunFolders(cat.root).runs_dir / f"{run_id}.json").unlink()


def test_a_record_of_a_newer_schema_is_named_not_misread(cat):
    path = RunFolders(cat.root).runs_dir / ("ab" * 16 + ".json")
    RunFolders(cat.root).runs_dir.mkdir(exist_ok=True)
    path.write_text(json.dumps({"recipe": "elderly", "run_id": "ab" * 16, "schema_version": SCHEMA_VERSION + 1}))
    try:
        with pytest.raises(CatalogError, match=r"unreadable run record \(run record schema version 3"):
            load_run(path)
        (problem,) = fsck(Catalog(cat.root)).problems
        assert problem.startswith(f"runs/{path.name}: unreadable run record (run record schema version")
    finally:
        path.unlink()
