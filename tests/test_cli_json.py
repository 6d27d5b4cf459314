"""Every `--format json` output of the CLI, from real `mana` processes on a real catalog, is
an object whose first key is ``schema_version``; the list outputs (query, sql, runs) carry
their rows under ``rows`` (mana/jsonout.py, README)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from catalogs import BANDAI, RECIPE, sample_catalog
from cli_json import SCHEMA_VERSION, json_rows, versioned

from mana import jsonout

ROOT = Path(__file__).resolve().parents[1]
LABELS = ("walk_normal_001", "walk_elderly_001", "run_normal_001")


def _mana(*args) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "mana.cli", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)


def _first_key(text: str) -> str:
    return next(iter(json.loads(text)))


def test_every_json_output_leads_with_its_schema_version(tmp_path):
    assert jsonout.SCHEMA_VERSION == SCHEMA_VERSION
    cat = sample_catalog(tmp_path, LABELS).root
    clip = json_rows(_mana("query", "-c", cat, "--tag", "content:run", "--format", "json").stdout)[0]["clip_id"]
    objects = {
        "ingest": ("ingest", "-c", tmp_path / "new", BANDAI / "dataset-2_run_normal_001.bvh"),
        "show": ("show", "-c", cat, clip),
        "lineage": ("lineage", "-c", cat, clip),
        "fsck": ("fsck", "-c", cat),
        "enrich": ("enrich", "-c", cat, "--recipe", RECIPE, "--dry-run"),
        "analogize": ("analogize", BANDAI / "dataset-2_walk_normal_001.bvh", BANDAI / "dataset-2_walk_elderly_001.bvh",
                      BANDAI / "dataset-2_run_normal_001.bvh", "-o", tmp_path / "bp.bvh", "--report",
                      tmp_path / "report.json"),
    }  # fmt: skip
    for name, args in objects.items():
        p = _mana(*args, "--format", "json")
        assert p.returncode == 0, (name, p.stderr)
        out = versioned(p.stdout)
        assert _first_key(p.stdout) == "schema_version" and not isinstance(out.get("rows"), list), name
    assert versioned(_mana(*objects["show"], "--format", "json").stdout)["clip_id"] == clip
    assert versioned(_mana(*objects["enrich"], "--format", "json").stdout)["would_compute"] == [clip]
    report = (tmp_path / "report.json").read_text()
    assert _first_key(report) == "schema_version" and versioned(report)["frames"]["b"] == 68
    lists = {
        "query": ("query", "-c", cat),
        "sql": ("sql", "-c", cat, "SELECT clip_id FROM clips ORDER BY clip_id"),
        "runs": ("runs", "-c", cat),
    }
    for name, args in lists.items():
        p = _mana(*args, "--format", "json")
        assert p.returncode == 0, (name, p.stderr)
        assert _first_key(p.stdout) == "schema_version", name
        json_rows(p.stdout)
    assert len(json_rows(_mana(*lists["query"], "--format", "json").stdout)) == 3
    assert [r["clip_id"] for r in json_rows(_mana(*lists["sql"], "--format", "json").stdout)] == sorted(
        r["clip_id"] for r in json_rows(_mana(*lists["query"], "--format", "json").stdout)
    )
    assert json_rows(_mana(*lists["runs"], "--format", "json").stdout) == []  # none yet: still an object
