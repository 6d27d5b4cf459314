"""Example pairs are scored, and an unfit one (a fragment of a take, NOTES 21) is left out."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from engine.analogy import analogize
from engine.config import AnalogyConfig
from engine.errors import AnalogyError
from engine.pairs import PairLimits, PairScore, judge, length_ratio, verdict

SAMPLES = Path(__file__).resolve().parents[1] / "data_samples" / "bandai"


@pytest.fixture(scope="module")
def fragment_case(clip):
    """Two pairs, the second a 31-frame cut of a walk against a full styled take."""
    a1, a2 = clip("walk_normal_001"), clip("walk_normal_002")
    ap = clip("walk_masculine_001")
    b = clip("run_normal_001")
    return a1, a2.trim(100, 131), ap, b


def test_length_ratio_is_longer_over_shorter():
    assert length_ratio(31, 242) == length_ratio(242, 31) == pytest.approx(242 / 31)
    assert length_ratio(100, 100) == 1.0


def test_judge_excludes_beyond_limits_and_warns_near_them():
    scores = judge(
        [
            PairScore(0, 273, 198, 1.38, 104.0, 0.29),
            PairScore(1, 31, 242, 7.8, 139.0, 1.9),  # a fragment (its residual alone is no reason)
            PairScore(2, 200, 210, 1.05, 320.0, 0.3),  # costly alignment, within the limit
            PairScore(3, 200, 210, 1.05, 500.0, 0.3),  # beyond it
        ],
        PairLimits(),
    )
    assert [s.excluded for s in scores] == [False, True, False, True]
    assert scores[0].reasons == []
    assert scores[1].reasons == ["A/A' lengths 31/242 frames 7.8 > 5"]
    assert "320" in scores[2].reasons[0] and "is high" in scores[2].reasons[0]
    assert scores[3].reasons == ["A'->A alignment cost per frame 500 > 450"]
    # A limit on the residual, when asked for, excludes too.
    assert judge([PairScore(0, 273, 198, 1.38, 104.0, 1.9)], PairLimits(fit_residual=1.5))[0].excluded
    line = verdict(scores)
    assert line.startswith("pair 1 excluded: A/A' lengths 31/242") and "pair 2 kept" in line
    assert "\n" not in line


def test_fragment_pair_is_excluded_and_b_prime_is_the_good_pairs(fragment_case):
    a1, frag, ap, b = fragment_case
    both = analogize([a1, frag], [ap, ap], b)
    d = both.diagnostics
    assert d.excluded_pairs == [1]
    assert [s["excluded"] for s in d.pair_scores] == [False, True]
    assert d.pair_scores[1]["length_ratio"] == pytest.approx(198 / 31)
    assert d.pair_scores[0]["length_ratio"] == pytest.approx(273 / 198)
    assert d.verdict.startswith("pair 1 excluded: A/A' lengths 31/198 frames")
    # Every pair given is scored; a pair its own scores exclude is never aligned to a target.
    assert set(d.alignment_costs) == {"A0->B", "A'0->A0", "A'1->A1"}
    assert d.pair_weights == [1.0, 0.0] and d.left_out == [1]
    alone = analogize(a1, ap, b)
    assert alone.diagnostics.verdict == "" and alone.diagnostics.excluded_pairs == []
    assert both.motion.n_frames == alone.motion.n_frames
    np.testing.assert_allclose(both.motion.channels, alone.motion.channels, atol=1e-9)
    # Fitted anyway, the fragment changes B' a lot: the exclusion is what keeps it away.
    forced = analogize([a1, frag], [ap, ap], b, AnalogyConfig(pair_limits=None))
    assert forced.diagnostics.excluded_pairs == [] and forced.diagnostics.verdict == ""
    n = min(forced.motion.n_frames, alone.motion.n_frames)
    assert np.abs(forced.motion.channels[:n] - alone.motion.channels[:n]).max() > 5.0  # degrees / cm


def test_every_pair_unfit_is_an_error(fragment_case):
    _, frag, ap, b = fragment_case
    with pytest.raises(AnalogyError, match=r"run_normal_001.*every example pair looks unfit: pair 0 excluded"):
        analogize(frag, ap, b)


def test_cli_reports_pair_scores_and_refuses_all_bad(tmp_path):
    names = ("walk_normal_001", "walk_masculine_001", "run_normal_001")
    walk, styled, run = (SAMPLES / f"dataset-2_{x}.bvh" for x in names)
    out = tmp_path / "x.bvh"
    p = subprocess.run(
        [sys.executable, "-m", "mana.cli", "analogize", walk, styled, run, "-o", out, "--range-a", "100:131"],
        capture_output=True, text=True, timeout=120,
    )
    assert p.returncode == 1
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert "every example pair looks unfit" in p.stderr and "31/198" in p.stderr
    assert not out.exists()
    p = subprocess.run(
        [sys.executable, "-m", "mana.cli", "analogize", walk, styled, run, "-o", out,
         "--pair", walk, styled, "--range-a", "100:131", "--no-cleanup", "--report", tmp_path / "r.json"],
        capture_output=True, text=True, timeout=120,
    )
    assert p.returncode == 0, p.stderr
    assert "pair 0: EXCLUDED" in p.stdout and "pair 1: fitted" in p.stdout
    assert "verdict: pair 0 excluded: A/A' lengths 31/198" in p.stdout
    report = json.loads((tmp_path / "r.json").read_text())  # what --format json prints
    assert report["verdict"].startswith("pair 0 excluded") and report["diagnostics"]["excluded_pairs"] == [0]
    assert [s["excluded"] for s in report["diagnostics"]["pair_scores"]] == [True, False]


def test_index_parts_written_before_the_pair_columns_still_read(tmp_path):
    import h5py
    import pyarrow.parquet as pq

    from catalog import Catalog
    from catalog.ingest import ingest
    from catalog.integrity import LEGACY_RECORDS, RECORDS
    from catalog.schema import INDEX_SCHEMA

    src = tmp_path / "src"
    src.mkdir()
    (src / "dataset-2_run_normal_001.bvh").write_bytes((SAMPLES / "dataset-2_run_normal_001.bvh").read_bytes())
    cat = Catalog.create(tmp_path / "cat")
    assert ingest(cat, [src], workers=1).ok
    new = ("foot_slide_own_before", "foot_slide_own_after", "pair_scores", "excluded_pairs", "verdict")
    for part in cat.index_dir.glob("part-*.parquet"):  # as an older mana wrote it: no commit records either
        t = pq.read_table(part)
        pq.write_table(t.drop_columns(list(new)), part)
        assert not set(new) & set(pq.read_schema(part).names)
    for records in (RECORDS, LEGACY_RECORDS):
        (cat.index_dir / records).unlink(missing_ok=True)
    for shard in cat.shards.glob("shard-*.h5"):
        with h5py.File(shard, "r+") as f:
            del f.attrs["index_part_sha256"]
    for cache in cat.cache_dir.glob("index-*.arrow"):
        cache.unlink()
    table = Catalog(cat.root).table()
    assert table.schema.equals(INDEX_SCHEMA) and table.num_rows == 1
    assert all(table.column(c).to_pylist() == [None] for c in new)
