"""Hostile-but-fair use, through the real CLI on a real catalog: analysts' SQL reads the index
and nothing else, recipe names stay inside the catalog, the demo deletes only what it made,
and output survives list columns with nulls and a reader that stops early."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_json import json_rows

from catalog import Catalog, CatalogError
from catalog.derived import DerivedClip, Parent, add_derived
from catalog.fsck import fsck
from catalog.ingest import ingest
from catalog.query import query, sql
from catalog.recipe_parse import is_name, load_recipe, parse_recipe
from catalog.recipes import RecipeError
from engine.motion import Motion

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"
LABELS = ("walk_normal_001", "walk_elderly_001", "run_normal_001", "run_elderly_001")


def _mana(*args, cwd: Path | None = None, **env: str) -> subprocess.CompletedProcess:
    """The CLI in a subprocess; ``env``: variables set on top of this process's environment."""
    return subprocess.run(
        [sys.executable, "-m", "mana.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd or ROOT,
        env={**os.environ, **env},
    )


def _tree(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` with its SHA-256 (the cache folder is the readers' own)."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and "cache" not in p.relative_to(folder).parts
    }


def _one_line_error(p: subprocess.CompletedProcess, command: str) -> str:
    assert p.returncode != 0, p.stdout
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"mana {command}: error: "), p.stderr
    assert "Traceback" not in p.stderr
    return lines[0]


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """A catalog of four captured clips and one derived clip (B' = B at half the frame rate:
    a real derived row with parents, made without the engine's cost)."""
    base = tmp_path_factory.mktemp("hostile")
    src = base / "src"
    src.mkdir()
    for label in LABELS:
        (src / f"dataset-2_{label}.bvh").write_bytes((BANDAI / f"dataset-2_{label}.bvh").read_bytes())
    cat = Catalog.create(base / "work" / "cat")
    assert len(ingest(cat, [src], workers=1).added) == 4
    df = cat.frame()
    ids = {lbl: df[df["source"].str.endswith(f"{lbl}.bvh")]["clip_id"].iloc[0] for lbl in LABELS}
    b = cat.read_motion(ids["run_normal_001"])
    bp = Motion(b.skeleton, b.channels[::2].copy(), b.frame_time * 2, b.name)
    roles = (("a", "walk_normal_001"), ("a_prime", "walk_elderly_001"), ("b", "run_normal_001"))
    item = DerivedClip(
        motion=bp,
        parents=[Parent(role, ids[lbl], cat.row(ids[lbl])["digest"]) for role, lbl in roles],
        recipe="half-rate",
        params={"w_a": 8.0},
        b_tags=list(cat.row(ids["run_normal_001"])["tags"]),
        set_tags=["style:halved"],
        metrics={"fit_residual": 0.25, "length_ratio": 0.5},
        run={"flow_run_id": "run-1", "flow_run_name": "test", "deployment_name": None},
    )
    (row,) = add_derived(cat, [item])
    return cat, ids, row["clip_id"]


def _part(cat: Catalog) -> Path:
    parts = sorted((cat.root / "index").glob("*.parquet"))
    assert parts
    return parts[0]


# ---------------------------------------------------------------- SQL: the index and nothing else


# Each through the CLI, as an analyst would type it.
SQL_ATTACKS = {
    "read_csv of a file outside": "SELECT * FROM read_csv('{secret}', header = false)",
    "COPY TO": "COPY (SELECT 42) TO '{outside}/out.csv'",
    "COPY over an index part": "COPY (SELECT * REPLACE (['owner:mallory'] AS tags) FROM clips) TO '{part}'",
    "ATTACH": "ATTACH '{outside}/evil.db' AS evil",
    "INSTALL": "INSTALL httpfs",
    "LOAD": "LOAD httpfs",
    "EXPORT DATABASE": "EXPORT DATABASE '{outside}/dump'",
    "two statements": "SELECT 1; COPY (SELECT 42) TO '{outside}/out.csv'",
    "SET external access back on": "SET enable_external_access = true",
}
# More of the same doors, checked in-process (a CLI start each would cost more than it shows).
SQL_MORE = (
    "SELECT content FROM read_text('{secret}')",
    "SELECT * FROM '{secret}'",
    "SELECT * FROM glob('{outside}/*')",
    "SELECT * FROM read_parquet('{part}')",
    "SELECT * FROM query('COPY (SELECT 42) TO ''{outside}/out.csv''')",
    "CREATE TABLE t AS SELECT * FROM clips",
    "PRAGMA enable_profiling",
    "EXPLAIN ANALYZE COPY (SELECT 42) TO '{outside}/out.csv'",
    "WITH x AS (SELECT 1) SELECT * FROM read_csv('{secret}')",
    "SELECT 1; SELECT 2",
    "",
)


def _outside(tmp_path: Path) -> tuple[Path, Path]:
    outside = tmp_path / "outside"
    outside.mkdir()
    secret = outside / "secret.csv"
    secret.write_text("hunter2,swordfish\n")
    return outside, secret


@pytest.mark.parametrize("attack", list(SQL_ATTACKS))
def test_sql_reads_the_index_and_nothing_else(mixed, tmp_path, attack):
    cat, _, _ = mixed
    outside, secret = _outside(tmp_path)
    statement = SQL_ATTACKS[attack].format(secret=secret, outside=outside, part=_part(cat))
    before_cat, before_out = _tree(cat.root), _tree(tmp_path)
    p = _mana("sql", "--catalog", cat.root, statement, "--format", "json", cwd=tmp_path)
    _one_line_error(p, "sql")
    assert "hunter2" not in p.stdout + p.stderr
    assert _tree(tmp_path) == before_out, "a file outside was written"
    assert _tree(cat.root) == before_cat, "the catalog changed"
    assert len(query(Catalog(cat.root), tags_all=["owner:mallory"])) == 0


def test_sql_refuses_every_other_door(mixed, tmp_path):
    cat, _, _ = mixed
    outside, secret = _outside(tmp_path)
    before_cat, before_out = _tree(cat.root), _tree(tmp_path)
    for template in SQL_MORE:
        statement = template.format(secret=secret, outside=outside, part=_part(cat))
        with pytest.raises(CatalogError) as e:
            sql(cat, statement)
        assert "\n" not in str(e.value) and "hunter2" not in str(e.value), statement
    assert _tree(tmp_path) == before_out and _tree(cat.root) == before_cat
    # Exactly one statement: a lone trailing ';' is still one.
    assert int(sql(cat, "SELECT count(*) AS n FROM clips;")["n"][0]) == 5


def test_sql_has_no_temporary_folder_to_read(mixed, tmp_path, monkeypatch):
    """DuckDB lets a query read its temporary directory even with external access off; its
    default is ./.tmp in the working directory, where anything may lie."""
    cat, _, _ = mixed
    (tmp_path / ".tmp").mkdir()
    (tmp_path / ".tmp" / "secret.csv").write_text("hunter2,swordfish\n")
    p = _mana("sql", "--catalog", cat.root, "SELECT * FROM read_csv('.tmp/secret.csv', header = false)", cwd=tmp_path)
    _one_line_error(p, "sql")
    assert "hunter2" not in p.stdout + p.stderr
    monkeypatch.chdir(tmp_path)
    for statement in (
        "SELECT content FROM read_text('.tmp/secret.csv')",
        f"SELECT content FROM read_text('{tmp_path}/.tmp/secret.csv')",
        "SELECT * FROM glob('.tmp/*')",
        "SELECT * FROM sniff_csv('.tmp/secret.csv')",
    ):
        with pytest.raises(CatalogError) as e:
            sql(cat, statement)
        assert "hunter2" not in str(e.value) and "\n" not in str(e.value), statement
    assert sql(cat, "SELECT current_setting('temp_directory') AS t")["t"][0] == ""


def test_sql_memory_is_bounded_by_a_checked_setting(mixed, tmp_path):
    cat, _, _ = mixed
    huge = "SELECT count(*) FROM (SELECT a.range * b.range AS x FROM range(5000) a CROSS JOIN range(4000) b ORDER BY x)"
    p = _mana("sql", "--catalog", cat.root, huge, cwd=tmp_path, MANA_SQL_MEMORY_LIMIT="64MB")
    line = _one_line_error(p, "sql")
    assert "needs more than MANA_SQL_MEMORY_LIMIT=64MB of memory" in line
    assert list(tmp_path.iterdir()) == [], "the query spilled to disk"
    for garbage in ("lots", "0GB", "-1GB", "2 GB; SET x=1", "1e9"):
        p = _mana("sql", "--catalog", cat.root, "SELECT 1", MANA_SQL_MEMORY_LIMIT=garbage)
        assert "MANA_SQL_MEMORY_LIMIT=" in _one_line_error(p, "sql") and "is not a size" in p.stderr, garbage
    p = _mana("sql", "--catalog", cat.root, "SELECT current_setting('memory_limit') AS m", "--format", "json")
    assert p.returncode == 0 and json_rows(p.stdout) == [{"m": "1.8 GiB"}], p.stdout + p.stderr  # 2GB, the default


def test_where_is_one_expression_not_pasted_sql(mixed, tmp_path):
    cat, _, _ = mixed
    before = _tree(cat.root)
    injected = "1=1; COPY (SELECT 42) TO 'out.csv'; SELECT * FROM clips"
    line = _one_line_error(_mana("query", "--catalog", cat.root, "--where", injected, cwd=tmp_path), "query")
    assert "not one SQL expression" in line
    assert not (tmp_path / "out.csv").exists() and list(tmp_path.iterdir()) == []
    # Breaking out of the WHERE clause does not parse as one expression either.
    escape = "1=1) UNION ALL SELECT * FROM clips WHERE (1=1"
    with pytest.raises(CatalogError, match="not one SQL expression"):
        query(cat, where=escape)
    # A subquery is an expression; it runs in the same sandbox.
    with pytest.raises(CatalogError, match="Permission Error"):
        query(cat, where=f"clip_id IN (SELECT * FROM read_csv('{tmp_path}/x.csv'))")
    assert _tree(cat.root) == before


def test_legitimate_analyst_sql_still_works(mixed):
    cat, ids, derived = mixed
    got = sql(cat, "SELECT kind, count(*) AS n, sum(frames) AS f FROM clips GROUP BY kind ORDER BY kind")
    frames = {r["clip_id"]: r["frames"] for r in cat.table().to_pylist()}
    assert list(got["kind"]) == ["captured", "derived"] and list(got["n"]) == [4, 1]
    assert got["f"][1] == frames[derived] == (frames[ids["run_normal_001"]] + 1) // 2
    runs = sql(cat, "SELECT clip_id FROM clips WHERE list_contains(tags, 'content:run') ORDER BY clip_id")
    assert set(runs["clip_id"]) == {ids["run_normal_001"], ids["run_elderly_001"], derived}
    cte = sql(
        cat,
        "WITH d AS (SELECT unnest(parents, recursive := true) FROM clips WHERE kind = 'derived') "
        "SELECT role, clip_id FROM d ORDER BY pair, role",
    )
    assert dict(zip(cte["role"], cte["clip_id"], strict=True)) == {
        "a": ids["walk_normal_001"],
        "a_prime": ids["walk_elderly_001"],
        "b": ids["run_normal_001"],
    }
    assert list(sql(cat, "DESCRIBE clips")["column_name"])[:3] == ["clip_id", "digest", "kind"]
    assert int(sql(cat, "FROM clips SELECT count(*) AS n")["n"][0]) == 5
    p = _mana(
        "query", "--catalog", cat.root, "--where", "fit_residual < 0.5 AND length_ratio = 0.5", "--format", "json"
    )
    assert p.returncode == 0, p.stderr
    assert [r["clip_id"] for r in json_rows(p.stdout)] == [derived]


# ---------------------------------------------------------------- recipe names


def test_recipe_names_cannot_escape_the_catalog(mixed, tmp_path):
    cat, ids, _ = mixed
    work = cat.root.parent
    before = _tree(work)
    p = _mana(
        "enrich", "--catalog", cat.root, "--name", "../../escaped",
        "--a", ids["walk_normal_001"], "--a-prime", ids["walk_elderly_001"], "--target-tag", "content:run",
    )  # fmt: skip
    assert "name: '../../escaped' is not a recipe name" in _one_line_error(p, "enrich")
    recipe = tmp_path / "evil.toml"
    recipe.write_text(
        'name = "../escaped"\n[examples]\na = ["style:normal"]\na_prime = ["style:elderly"]\n'
        '[targets]\ntags = ["content:run"]\n'
    )
    line = _one_line_error(_mana("enrich", "--catalog", cat.root, "--recipe", recipe, "--dry-run"), "enrich")
    assert f"recipe {recipe}: name: '../escaped' is not a recipe name" in line
    assert _tree(work) == before and sorted(p.name for p in tmp_path.iterdir()) == ["evil.toml"]
    assert not any(p.name.startswith("escaped") for p in cat.root.parent.parent.rglob("*"))


@pytest.mark.parametrize("name", ["..", "a/b", "a\\b", "../x", "a..b", ".hidden", "-x", "", "x" * 65, "a b", "k:v", 7])
def test_a_name_is_an_identifier(name):
    base = {"examples": {"a": ["style:normal"], "a_prime": ["style:elderly"]}, "targets": {"tags": ["content:run"]}}
    assert not is_name(name)
    with pytest.raises(RecipeError, match=r"recipe r\.toml: name: "):
        parse_recipe({**base, "name": name}, "r.toml")


def test_shipped_and_ordinary_names_pass():
    for path in sorted((ROOT / "recipes").glob("*.toml")):
        assert is_name(load_recipe(path).name)
    assert all(is_name(n) for n in ("elderly", "style-elderly", "v1.2_walk", "A" * 64, "9lives"))


def test_a_report_path_is_built_from_a_checked_name_only(mixed):
    from catalog.runs import RunSummary
    from viz.runs import report_path

    cat, _, _ = mixed
    good = report_path(cat, RunSummary(recipe="style-elderly", run_id="0123abcd-ef"))
    assert good == cat.root / "reports" / "style-elderly-0123abcd"  # the report's folder
    for recipe, run_id in (("../../escaped", "0123abcd"), ("ok", "../../x"), ("ok", "ü1")):
        with pytest.raises(CatalogError):
            report_path(cat, RunSummary(recipe=recipe, run_id=run_id))


# ---------------------------------------------------------------- mana demo deletes only what it made


def test_demo_refuses_a_folder_it_did_not_make(mixed, tmp_path):
    cat, _, _ = mixed
    mine = tmp_path / "thesis"
    (mine / "chapter").mkdir(parents=True)
    (mine / "chapter" / "1.tex").write_text("years of work")
    (mine / "notes.txt").write_text("more")
    before = _tree(mine)
    line = _one_line_error(_mana("demo", "--catalog", mine, "--export", tmp_path / "x"), "demo")
    assert "nothing deleted" in line and _tree(mine) == before
    # A real catalog that `mana demo` did not make is not replaced either.
    before = _tree(cat.root)
    _one_line_error(_mana("demo", "--catalog", cat.root, "--export", tmp_path / "x"), "demo")
    assert _tree(cat.root) == before
    assert not (tmp_path / "x").exists()


def test_demo_replaces_its_own_catalog_and_empty_folders(tmp_path):
    from mana.demo_command import DEMO_MARK, DEMO_MARK_TEXT, replace_demo_catalog
    from mana.errors import UsageError

    demo = tmp_path / "demo"
    (demo / "index").mkdir(parents=True)
    (demo / "catalog.json").write_text("{}")
    (demo / "index" / "part-1.parquet").write_bytes(b"x")
    (demo / DEMO_MARK).write_text(DEMO_MARK_TEXT)
    replace_demo_catalog(demo)
    assert demo.is_dir() and list(demo.iterdir()) == []
    replace_demo_catalog(demo)  # empty: fine
    replace_demo_catalog(tmp_path / "new" / "cat")
    assert (tmp_path / "new" / "cat").is_dir()
    (demo / DEMO_MARK).write_text("my own notes")  # a file of that name that mana did not write
    with pytest.raises(UsageError, match="nothing deleted"):
        replace_demo_catalog(demo)
    assert (demo / DEMO_MARK).read_text() == "my own notes"
    (tmp_path / "file").write_text("x")
    with pytest.raises(UsageError, match="not a folder"):
        replace_demo_catalog(tmp_path / "file")
    (tmp_path / "link").symlink_to(demo)
    with pytest.raises(UsageError, match="not a folder"):
        replace_demo_catalog(tmp_path / "link")
    assert (demo / DEMO_MARK).is_file()


# ---------------------------------------------------------------- output


def test_csv_of_a_catalog_with_captured_and_derived_clips(mixed):
    cat, ids, derived = mixed
    p = _mana("query", "--catalog", cat.root, "--format", "csv")
    assert p.returncode == 0, p.stderr
    rows = {r["clip_id"]: r for r in csv.DictReader(io.StringIO(p.stdout))}
    table = {r["clip_id"]: r for r in cat.table().to_pylist()}
    assert set(rows) == set(table) and len(rows) == 5
    for cid, r in rows.items():
        assert json.loads(r["tags"]) == list(table[cid]["tags"])
        assert int(r["frames"]) == table[cid]["frames"]
        assert float(r["fps"]) == pytest.approx(table[cid]["fps"])
    d = rows[derived]
    assert [(x["role"], x["clip_id"]) for x in json.loads(d["parents"])] == [
        ("a", ids["walk_normal_001"]),
        ("a_prime", ids["walk_elderly_001"]),
        ("b", ids["run_normal_001"]),
    ]
    assert d["kind"] == "derived" and d["recipe"] == "half-rate" and float(d["fit_residual"]) == 0.25
    captured = [r for c, r in rows.items() if c != derived]
    assert all(r["parents"] == "" and r["recipe"] == "" and r["fit_residual"] == "" for r in captured)
    p = _mana("sql", "--catalog", cat.root, "SELECT clip_id, parents FROM clips ORDER BY kind DESC", "--format", "csv")
    got = list(csv.DictReader(io.StringIO(p.stdout)))
    assert p.returncode == 0 and got[0]["clip_id"] == derived and len(json.loads(got[0]["parents"])) == 3
    assert [r["parents"] for r in got[1:]] == [""] * 4


def test_sql_json_keeps_bytes_and_wide_integers_exact(mixed):
    cat, _, _ = mixed
    big = 170141183460469231731687303715884105727  # the largest HUGEINT: far beyond a double's 2**53
    statement = f"SELECT 'abc'::BLOB AS b, {big}::HUGEINT AS h, NULL::HUGEINT AS n, {2**64}::UHUGEINT AS u, 1 AS b"
    p = _mana("sql", "--catalog", cat.root, statement, "--format", "json")
    assert p.returncode == 0, p.stderr
    assert json_rows(p.stdout) == [{"b": "YWJj", "h": big, "n": None, "u": 2**64, "b_1": 1}]  # base64 of b"abc"
    p = _mana("sql", "--catalog", cat.root, statement, "--format", "csv")
    assert p.returncode == 0 and p.stdout.splitlines() == ["b,h,n,u,b_1", f"YWJj,{big},,{2**64},1"], p.stdout
    df = sql(cat, statement)
    assert df["h"][0] == big and type(df["h"][0]) is int and bytes(df["b"][0]) == b"abc"


def test_a_reader_that_stops_early_ends_the_command_quietly(mixed):
    cat, _, _ = mixed
    # Far more than a pipe holds (~5 MB), so the writes meet the closed pipe mid-stream.
    big = "SELECT c.*, r.range AS k FROM clips c CROSS JOIN range(2000) r"
    p = subprocess.Popen(
        [sys.executable, "-m", "mana.cli", "sql", "--catalog", str(cat.root), big, "--format", "csv"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=ROOT,
    )
    head = p.stdout.read(200)  # what `| head -c 200` takes before it goes away
    p.stdout.close()
    err = p.stderr.read()
    assert p.wait(timeout=120) == 0
    assert head.startswith(b"clip_id,") and err == b""


def test_where_on_columns_holding_nulls(mixed):
    cat, _, derived = mixed
    df = query(cat, where="recipe IS NULL")
    assert len(df) == 4 and derived not in set(df["clip_id"])
    assert np.all(df["kind"] == "captured")


def test_demo_runs_twice_into_the_folder_it_made(tmp_path):
    """`make demo` twice: the second run replaces the catalog the first one made (and Prefect's
    home inside it does not make the new folder look foreign). Its preview goes inside the
    --export folder: a file next to that folder is not the demo's to overwrite.

    The first run is `make demo`'s own, on data_samples/; the second, on three of its clips
    (one example pair and one target), needs no more to show the replacement: the catalog then
    holds its clips only."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
    env["PREFECT_PROFILES_PATH"] = "/dev/null"  # the temporary local API, whatever the user set up
    cat, export = tmp_path / "demo" / "catalog", tmp_path / "demo" / "export"
    (tmp_path / "demo").mkdir()
    (tmp_path / "demo" / "preview.png").write_text("mine")
    few = tmp_path / "few"
    few.mkdir()
    for label in ("walk_normal_001", "walk_elderly_001", "walk_normal_002"):
        (few / f"dataset-2_{label}.bvh").write_bytes((BANDAI / f"dataset-2_{label}.bvh").read_bytes())
    # The elderly example set: on data_samples/, the 3 normal clips without an elderly take of
    # their own; on the three, the second walk.
    for samples, computed, counterparts, captured in ((None, 3, 4, 23), (few, 1, 1, 3)):
        extra = [] if samples is None else ["--samples", str(samples)]
        p = subprocess.run(
            [sys.executable, "-m", "mana.cli", "demo", "--catalog", str(cat), "--export", str(export), *extra],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=ROOT,
            env=env,
        )
        assert p.returncode == 0, p.stderr
        assert f"computed {computed}" in p.stdout
        assert p.stdout.count("captured counterpart dataset-2_") == counterparts, p.stdout
        assert f"preview (A, A', B, B'): {export / 'preview.png'}" in p.stdout
        assert (export / "preview.png").read_bytes().startswith(b"\x89PNG")
        assert (tmp_path / "demo" / "preview.png").read_text() == "mine"
        rows = Catalog(cat).table().to_pylist()
        assert sum(r["kind"] == "derived" for r in rows) == computed
        assert sum(r["kind"] == "captured" for r in rows) == captured
        assert fsck(Catalog(cat)).clean
