"""Tables on a real terminal (a pseudo-terminal of 80 and of 120 columns, COLUMNS set alike),
from real `mana` processes on a real catalog: every clip id and run id printed is whole on
one line, no heading word is split, no line is wider than the terminal; what does not fit is
left out and named. `mana query`, `mana sql`, `mana runs` and `mana enrich`'s table."""

from __future__ import annotations

import fcntl
import os
import pty
import re
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest
from cli_json import json_rows
from rich.cells import cell_len

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"
LABELS = ("walk_normal_001", "walk_elderly_001", "run_normal_001", "raise-up-right-hand_normal_001")
LONG_TAG = "note:" + "a-long-tag-value-" * 6  # far past any column
ESCAPES = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b\][^\x07]*\x07|\r")
QUERY = ["name", "clip_id", "kind", "frames", "fps", "recipe", "fit_residual", "foot_slide_after", "tags"]
RUNS = ["run", "recipe", "status", "started (UTC)", "finished", "computed", "done before", "failed", "report"]
ENRICH = ["target", "clip", "B'", "status", "fit residual", "length ratio", "foot slide", "verdict"]


def _env(**extra: str) -> dict[str, str]:
    drop = ("PREFECT_", "DASK_", "MANA_", "NO_COLOR", "FORCE_COLOR", "COLUMNS", "LINES")
    env = {k: v for k, v in os.environ.items() if not k.startswith(drop)}
    return env | {"PYTHONPATH": str(ROOT), "PREFECT_SERVER_ANALYTICS_ENABLED": "false", "TERM": "xterm"} | extra


def _mana(*args, env: dict | None = None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "mana.cli", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, env=env or _env(), timeout=300, cwd=ROOT)


def _on_terminal(args: list, columns: int, env: dict | None = None) -> tuple[int, str]:
    """``mana ARGS`` with stdout on a pseudo-terminal ``columns`` wide (stderr on a pipe, where
    a progress bar would go): its exit status and the terminal's text, escape codes removed."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, columns, 0, 0))
    p = subprocess.Popen([sys.executable, "-m", "mana.cli", *map(str, args)], stdout=slave,
                         stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, cwd=ROOT,
                         env=(env or _env()) | {"COLUMNS": str(columns)})  # fmt: skip
    os.close(slave)
    seen = bytearray()
    while True:
        try:
            chunk = os.read(master, 1 << 16)
        except OSError:  # EIO: the other end closed
            break
        if not chunk:
            break
        seen += chunk
    os.close(master)
    return p.wait(timeout=300), ESCAPES.sub("", seen.decode("utf-8", "replace"))


def _check(text: str, columns: int, headings: list[str], ids: list[str]) -> list[str]:
    """Assert the table in ``text`` is within ``columns``, that each of ``ids`` it shows is
    whole on one line, and that its heading rows hold only whole words of ``headings``. Returns
    the headings shown, as read from the table."""
    lines = text.splitlines()
    assert lines and all(cell_len(ln) <= columns for ln in lines), text
    for i in ids:
        # A piece of the id anywhere (6 characters of its middle or its end) is the whole id.
        for piece in (i[len(i) // 2 - 3 : len(i) // 2 + 3], i[-6:]):
            assert text.count(piece) == text.count(i), (i, text)
    top = next(k for k, ln in enumerate(lines) if ln.startswith("┏"))
    bottom = next(k for k, ln in enumerate(lines) if ln.startswith("┡"))
    rows = [[c.strip() for c in ln.strip("┃").split("┃")] for ln in lines[top + 1 : bottom]]
    words = {w for h in headings for w in h.split()}
    shown = []
    for col in zip(*rows, strict=True):
        for part in col:
            assert set(part.split()) <= words, (part, text)
        shown.append(" ".join(p for p in col if p))
    assert set(shown) <= set(headings), shown
    return shown


@pytest.fixture(scope="module")
def cat(tmp_path_factory, warm_prefect) -> dict:
    """Four sample clips tagged with a long tag, and one real enrich run (of the run clip) with
    its table printed on an 80-column terminal (on a migrated Prefect database: conftest's
    ``warm_prefect``)."""
    root = tmp_path_factory.mktemp("terminal") / "cat"
    env = _env(MANA_CATALOG=str(root))
    p = _mana("ingest", *(BANDAI / f"dataset-2_{x}.bvh" for x in LABELS), "--tag", LONG_TAG, env=env)
    assert p.returncode == 0, p.stderr
    warm_prefect(root)
    walk, elderly = (json_rows(_mana("query", "--tag", "content:walk", "--tag", f"style:{s}", "--format", "json",
                                     env=env).stdout)[0]["clip_id"] for s in ("normal", "elderly"))  # fmt: skip
    enrich = ["enrich", "--name", "terminal", "--a", walk, "--a-prime", elderly, "--target-tag", "content:run",
              "--runner", "threads", "--workers", "1"]  # fmt: skip
    rc, first = _on_terminal(enrich, 80, env)
    assert rc == 0, first
    return {"root": root, "env": env, "enrich": enrich, "first": first}


def _ids(cat: dict) -> list[str]:
    return json_rows(_mana("query", "--format", "json", env=cat["env"]).stdout)


@pytest.mark.parametrize("columns", [80, 120])
def test_query_and_sql_keep_every_clip_id_whole(cat, columns):
    ids = [r["clip_id"] for r in _ids(cat)]
    assert len(ids) == 5  # four captured, one derived
    rc, text = _on_terminal(["query"], columns, cat["env"])
    assert rc == 0
    shown = _check(text, columns, QUERY, ids)
    assert shown[:2] == ["name", "clip_id"] and "tags" in shown
    assert all(text.count(i) == 1 for i in ids)  # every clip listed, its id on one line
    left_out = [c for c in QUERY if c not in shown]
    if left_out:
        assert f"(not shown at {columns} columns: {', '.join(left_out)})" in " ".join(text.split())
    assert "…" not in text and "note:a-long" in text  # folded, never elided
    sql = "SELECT clip_id, name, list_sort(tags) AS tags, parents FROM clips ORDER BY kind, name"
    rc, text = _on_terminal(["sql", sql], columns, cat["env"])
    assert rc == 0
    _check(text, columns, ["clip_id", "name", "tags", "parents"], ids)
    assert all(text.count(i) >= 1 for i in ids)


@pytest.mark.parametrize("columns", [80, 120])
def test_runs_and_enrich_keep_ids_and_heading_words_whole(cat, columns):
    runs = json_rows(_mana("runs", "--format", "json", env=cat["env"]).stdout)
    assert len(runs) == 1 and len(runs[0]["run_id"]) >= 32
    rc, text = _on_terminal(["runs"], columns, cat["env"])
    assert rc == 0
    shown = _check(text, columns, RUNS, [runs[0]["run_id"]])
    assert shown[0] == "run" and "status" in shown and runs[0]["run_id"] in text
    if columns == 120:
        assert "started (UTC)" in shown  # a two-word heading, each word whole
    # enrich's table: the real run's (80 columns), and the rerun's with nothing left to compute.
    derived = [r["clip_id"] for r in _ids(cat) if r["kind"] == "derived"]
    [target] = [r["clip_id"] for r in _ids(cat) if r["kind"] == "captured" and "content:run" in r["tags"]]
    rc, text = (0, cat["first"]) if columns == 80 else _on_terminal(cat["enrich"], columns, cat["env"])
    assert rc == 0
    shown = _check(text, columns, ENRICH, [target, *derived])
    assert ["clip", "B'"] == [h for h in shown if h in ("clip", "B'")]
    assert text.count(target) >= 1 and text.count(derived[0]) >= 1
