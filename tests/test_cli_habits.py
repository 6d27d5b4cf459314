"""The CLI as people use CLIs, each case a real `mana` process: pipes get plain full-width
tables, the catalog is `--catalog`/`-c` or `$MANA_CATALOG` for every command, `mana runs`
lists real enrich runs, `mana export` takes a selection or ids on stdin, `mana ingest` takes
files, `--runner dask` without prefect-dask says what to install, and the progress line says
what it waits for while Prefect starts.

One small catalog per module (four sample clips and two real enrich runs of one short target
each, one with stderr on a pseudo-terminal): the Prefect start is paid twice, not per test,
and on a migrated Prefect database.
"""

from __future__ import annotations

import fcntl
import json
import os
import pty
import re
import shutil
import socket
import struct
import subprocess
import sys
import termios
import threading
from pathlib import Path

import pytest
from cli_json import json_rows

from catalog import Catalog
from catalog.query import query
from catalog.runs import process_started
from engine.bvh import read_bvh

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"
LABELS = ("walk_normal_001", "walk_elderly_001", "run_normal_001", "raise-up-left-hand_normal_001")
FILES = [BANDAI / f"dataset-2_{label}.bvh" for label in LABELS]
LONG_TAG = "note:" + "a-very-long-tag-value-" * 8  # 181 characters: far past 80 columns
BOX = set("─━│┃┌┏┐┓└┗┘┛├┣┤┫┬┳┴┻┼╋╭╮╯╰═║╒╓╔╕╖╗╘╙╚╛╜╝╞╟╠╡╢╣╤╥╦╧╨╩╪╫╬…")
WAIT_S = 180


def _env(**extra: str) -> dict[str, str]:
    """The parent's environment without PREFECT_*/DASK_* settings, MANA_CATALOG or terminal
    hints, plus ``extra``."""
    drop = ("PREFECT_", "DASK_", "MANA_CATALOG", "NO_COLOR", "FORCE_COLOR", "COLUMNS", "TERM")
    env = {k: v for k, v in os.environ.items() if not k.startswith(drop)}
    env |= {"PYTHONPATH": str(ROOT), "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}
    return env | extra


def _mana(*args, env: dict | None = None, stdin: str | None = None, timeout: float = 120):
    return subprocess.run(
        [sys.executable, "-m", "mana.cli", *map(str, args)],
        capture_output=True,
        text=True,
        input=stdin,
        env=env or _env(),
        timeout=timeout,
        stdin=None if stdin is not None else subprocess.DEVNULL,
    )


def _on_pty(args: list, env: dict, which: str) -> tuple[int, str, str]:
    """Run ``mana ARGS`` with ``which`` ("stdout" or "stderr") on a pseudo-terminal 120
    columns wide and the other on a pipe; returns (status, stdout, stderr), the terminal's
    bytes decoded as they came (escape codes included)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    streams = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, which: slave}
    p = subprocess.Popen(
        [sys.executable, "-m", "mana.cli", *map(str, args)], env=env, stdin=subprocess.DEVNULL, **streams
    )
    os.close(slave)
    seen = bytearray()

    def drain() -> None:  # a terminal's buffer is small: read it as it fills
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the last writer closed it
                return
            if not chunk:
                return
            seen.extend(chunk)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        out, err = p.communicate(timeout=WAIT_S)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    reader.join(timeout=10)
    os.close(master)
    tty = seen.decode("utf-8", "replace")
    other = (out if which == "stderr" else err).decode("utf-8", "replace")
    return (p.returncode, other, tty) if which == "stderr" else (p.returncode, tty, other)


def _examples(cat: Path) -> tuple[list[str], list[str]]:
    return _ids(cat, "--tag", "content:walk", "--tag", "style:normal"), _ids(cat, "--tag", "style:elderly")


def _ids(cat: Path, *selection: str) -> list[str]:
    """The ids a selection finds, asked of the catalog in this process (the expected values of
    the tests; `mana query --format ids` itself is tested below)."""
    flags = {"--tag": "tags_all", "--any-tag": "tags_any", "--kind": "kind", "--recipe": "recipe"}
    given: dict = {"tags_all": [], "tags_any": []}
    for flag, value in zip(selection[::2], selection[1::2], strict=True):
        if isinstance(given.get(flags[flag]), list):
            given[flags[flag]].append(value)
        else:
            given[flags[flag]] = value
    return sorted(query(Catalog(cat), **given)["clip_id"])


@pytest.fixture(scope="module")
def cat(tmp_path_factory, warm_prefect) -> dict:
    """A catalog of four sample clips (all tagged LONG_TAG), enriched by two real runs: the run
    clip with stderr on a terminal, then the raise-up-left-hand clip with stderr on a pipe.
    Prefect's state in the catalog is a migrated one (conftest's ``warm_prefect``): the progress
    line says what it waits for however long the start takes."""
    root = tmp_path_factory.mktemp("habits") / "cat"
    env = _env(MANA_CATALOG=str(root))
    p = _mana("ingest", *FILES, "--tag", LONG_TAG, env=env)
    assert p.returncode == 0, p.stderr
    warm_prefect(root)
    [walk], [elderly] = _examples(root)
    runs = {}
    for name, on_tty, target in (("habits-tty", True, "run"), ("habits-pipe", False, "raise-up-left-hand")):
        args = ["enrich", "--name", name, "--a", walk, "--a-prime", elderly, "--target-tag", f"content:{target}"]
        args += ["--set-tag", f"made:{name}", "--runner", "threads", "--workers", "1"]
        if on_tty:
            runs[name] = _on_pty(args, env, "stderr")
        else:
            q = subprocess.run(
                [sys.executable, "-m", "mana.cli", *args], capture_output=True, text=True, env=env, timeout=WAIT_S
            )
            runs[name] = (q.returncode, q.stdout, q.stderr)
        assert runs[name][0] == 0, runs[name]
    return {"root": root, "env": env, "runs": runs}


def _plain(text: str) -> None:
    assert not BOX & set(text), text
    assert "\x1b" not in text, repr(text)


def test_pipes_get_full_width_plain_tables(cat):
    root = cat["root"]
    p = _mana("query", "-c", root, "--kind", "captured")
    assert p.returncode == 0, p.stderr
    _plain(p.stdout)
    lines = p.stdout.splitlines()
    assert lines[0].split()[:3] == ["name", "clip_id", "kind"] and lines[0].split()[-1] == "tags"
    rows = {ln.split()[1]: ln for ln in lines[1:-1]}  # by clip id, the column after the name
    assert sorted(rows) == sorted(_ids(root, "--kind", "captured")) and len(rows) == 4
    assert all(LONG_TAG in ln and len(ln) > 200 for ln in rows.values())  # one line each, nothing cut
    assert lines[-1] == "4 row(s)"
    # the columns line up: each heading starts where its values start
    start = lines[0].index("tags")
    assert all(ln[start:].startswith("content:") for ln in rows.values())

    [clip] = _ids(root, "--tag", "content:run", "--kind", "captured")
    show = _mana("show", "-c", root, clip)
    _plain(show.stdout)
    fields = dict(ln.split(None, 1) for ln in show.stdout.splitlines()[2:])
    assert fields["clip_id"] == clip and LONG_TAG in fields["tags"] and fields["source"] == str(FILES[2])

    sql = _mana("sql", "-c", root, "SELECT clip_id, list_sort(tags) AS tags FROM clips ORDER BY clip_id")
    _plain(sql.stdout)
    assert sum(LONG_TAG in ln for ln in sql.stdout.splitlines()) == 6  # 4 captured + 2 derived

    [b_prime] = _ids(root, "--recipe", "habits-tty")
    lineage = _mana("lineage", "-c", root, b_prime)
    _plain(lineage.stdout)
    tree = lineage.stdout.splitlines()
    b_name = FILES[2].stem
    assert tree[0] == f"{b_name} -> habits-tty  {b_prime}  recipe habits-tty"
    assert f"  [b] {b_name}  {clip}  {FILES[2]}" in tree[1:]

    # the enrich summary printed to a pipe: plain, B' id whole
    _, out, _ = cat["runs"]["habits-tty"]
    _plain(out)
    [row] = [ln for ln in out.splitlines() if ln.startswith(b_name + " ")]
    assert row.split()[:4] == [b_name, clip, b_prime, "computed"]


def test_a_terminal_gets_a_drawn_table_without_colour_under_no_color(cat):
    env = cat["env"] | {"NO_COLOR": "1"}
    status, out, _ = _on_pty(["query", "--kind", "captured"], env, "stdout")
    assert status == 0
    assert BOX & set(out)  # drawn by rich on a terminal
    assert not re.search(r"\x1b\[[0-9;]*3[0-9](;[0-9]+)*m", out), repr(out[:300])  # no colour codes
    assert "4 row(s)" in out


def test_mana_catalog_is_every_command_s_default(tmp_path):
    env = _env(MANA_CATALOG=str(tmp_path / "env-cat"))
    assert _mana("init", env=env).returncode == 0
    assert (tmp_path / "env-cat").is_dir()
    p = _mana("ingest", FILES[0], "--format", "json", env=env)
    assert p.returncode == 0 and json.loads(p.stdout)["added"] == 1, p.stderr
    q = _mana("query", "--format", "json", env=env)
    assert [r["source"] for r in json_rows(q.stdout)] == [str(FILES[0])]
    # --catalog wins over the variable
    assert _mana("init", "--catalog", tmp_path / "other", env=env).returncode == 0
    q = _mana("query", "-c", tmp_path / "other", "--format", "json", env=env)
    assert json_rows(q.stdout) == []
    # neither: one line, naming both ways
    for verb in (["query"], ["ingest", FILES[0]], ["runs"], ["report", "-o", tmp_path / "r"], ["init"]):
        p = _mana(*verb)
        assert p.returncode == 2 and "no catalog: give --catalog CAT or set MANA_CATALOG" in p.stderr, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1
    assert "MANA_CATALOG" in _mana("export", "--help").stdout


def test_init_takes_catalog_as_option_and_still_as_positional(tmp_path):
    for n, args in enumerate((["--catalog"], ["-c"], [])):
        path = tmp_path / f"c{n}"
        p = _mana("init", *args, path)
        assert p.returncode == 0 and p.stdout.strip() == f"catalog ready: {path}", p.stderr
        assert (path / "index").is_dir()
        assert ("deprecated" in p.stderr) == (not args)
    p = _mana("init", tmp_path / "x", "--catalog", tmp_path / "y")
    assert p.returncode == 2 and "two catalogs given" in p.stderr
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_runs_lists_the_real_runs_newest_first(cat, tmp_path):
    root = cat["root"]
    p = _mana("runs", "-c", root, "--format", "json")
    assert p.returncode == 0, p.stderr
    runs = json_rows(p.stdout)
    assert [r["recipe"] for r in runs] == ["habits-pipe", "habits-tty"]
    for r in runs:
        assert r["status"] == "completed" and (r["computed"], r["failed"], r["targets"]) == (1, 0, 1)
        assert Path(r["report"]).is_file() and Path(r["report"]).parent.parent == root / "reports"
        assert (root / "runs" / f"{r['run_id']}.json").is_file()
        assert r["started_at"] <= r["finished_at"]
    table = _mana("runs", "-c", root)
    _plain(table.stdout)
    lines = table.stdout.splitlines()
    assert lines[0].split()[:3] == ["run", "recipe", "status"] and lines[-1] == "2 run(s)"
    for r, line in zip(runs, lines[1:3], strict=True):
        assert line.startswith(r["run_id"] + "  ") and line.endswith(r["report"]) and " completed " in line

    # records left "running": by a live process (this one), by one that is gone (killed)
    copy = tmp_path / "cat"
    shutil.copytree(root, copy, ignore=shutil.ignore_patterns(".prefect"))
    gone = subprocess.Popen(["true"])
    gone.wait()  # its pid now names no process
    record = json.loads((root / "runs" / f"{runs[0]['run_id']}.json").read_text())
    for run_id, pid, started in (("1" * 32, os.getpid(), "2999-01-01T00:00:00+00:00"), ("2" * 32, gone.pid, "2998")):
        live = record | {"run_id": run_id, "status": "running", "pid": pid, "host": socket.gethostname()}
        live["pid_started"] = process_started(os.getpid()) if pid == os.getpid() else 1.0
        (copy / "runs" / f"{run_id}.json").write_text(json.dumps(live | {"started_at": started, "finished_at": None}))
    listed = json_rows(_mana("runs", "-c", copy, "--format", "json").stdout)
    assert [(r["run_id"][:1], r["status"], r["alive"]) for r in listed[:2]] == [
        ("1", "running", True),
        ("2", "running", False),
    ]
    assert [r["alive"] for r in listed[2:]] == [None, None]
    lines = _mana("runs", "-c", copy).stdout.splitlines()
    assert lines[1].split()[2] == "running" and lines[2].split()[2:4] == ["never", "finished"]

    # an unreadable record is named on stderr, the others still listed, exit status 1
    (copy / "runs" / "broken.json").write_text("{not json")
    p = _mana("runs", "-c", copy, "--format", "json")
    assert p.returncode == 1 and len(json_rows(p.stdout)) == 4
    assert "broken.json: unreadable run record" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def _exported(out: Path) -> dict[str, Path]:
    """Exported files by the clip id in their name."""
    files = sorted(out.glob("*.bvh"))
    return {re.search(r"c[0-9a-f]{16}", f.stem).group(0): f for f in files}


def test_export_by_selection_and_from_stdin(cat, tmp_path):
    root, env = cat["root"], cat["env"]
    derived = _ids(root, "--kind", "derived")
    selection = ["--kind", "derived", "--any-tag", "content:run", "--any-tag", "content:raise-up-left-hand"]
    p = _mana("export", *selection, "-o", tmp_path / "sel", env=env)
    assert p.returncode == 0, p.stderr
    got = _exported(tmp_path / "sel")
    assert sorted(got) == sorted(derived) and len(derived) == 2
    assert sorted(p.stdout.split()) == sorted(map(str, got.values()))
    frames = json_rows(_mana("query", "--kind", "derived", "--format", "json", env=env).stdout)
    for row in frames:
        assert read_bvh(got[row["clip_id"]]).n_frames == row["frames"]

    # ids on stdin: `mana query --format ids | mana export -`, and a csv column with its heading
    walks = _ids(root, "--tag", "content:walk")
    listed = _mana("query", "--tag", "content:walk", "--format", "ids", env=env).stdout
    assert sorted(listed.splitlines()) == walks and len(walks) == 2
    for text, out in ((listed, "ids"), ("clip_id\n" + "\n".join(walks) + "\n\n", "csv")):
        p = _mana("export", "-", "-o", tmp_path / out, env=env, stdin=text)
        assert p.returncode == 0, p.stderr
        assert sorted(_exported(tmp_path / out)) == sorted(walks) and len(walks) == 2

    for args, why in (
        ([derived[0], "--tag", "content:run"], "not both"),
        ([], "give CLIP ids"),
        (["--tag", "style:nonexistent"], "no clip matches"),
    ):
        p = _mana("export", *args, "-o", tmp_path / "bad", env=env)
        assert p.returncode == 1 and why in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not (tmp_path / "bad").exists()


def test_ingest_takes_files_and_fails_bad_paths_alone(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("not motion")
    missing = tmp_path / "missing.bvh"
    p = _mana("ingest", FILES[1], missing, notes, "-c", tmp_path / "cat", "--format", "json")
    assert p.returncode == 1, p.stderr
    report = json.loads(p.stdout)
    assert report["added"] == 1 and report["failed"] == 2
    assert {f["path"]: f["reason"] for f in report["failures"]} == {
        str(missing): "no such file or folder",
        str(notes): "not a .bvh file",
    }
    rows = json_rows(_mana("query", "-c", tmp_path / "cat", "--format", "json").stdout)
    assert [r["source"] for r in rows] == [str(FILES[1])]
    # the table form names each failed path on one line of its own
    t = _mana("ingest", missing, "-c", tmp_path / "cat")
    assert t.returncode == 1
    assert f"{missing}  no such file or folder" in t.stdout.splitlines()


def test_runner_dask_without_prefect_dask_says_what_to_install(cat):
    """prefect-dask is made absent for this process only (None in sys.modules is how Python
    marks a module that cannot be imported), then mana's own main runs."""
    root = cat["root"]
    [walk], [elderly] = _examples(root)
    absent = "import sys; sys.modules['prefect_dask'] = None; from mana.cli import main; sys.exit(main(sys.argv[1:]))"
    args = ["enrich", "-c", root, "--name", "habits-dask", "--a", walk, "--a-prime", elderly]
    args += ["--target-tag", "content:run", "--runner", "dask"]
    p = subprocess.run(
        [sys.executable, "-c", absent, *map(str, args)], capture_output=True, text=True, env=cat["env"], timeout=120
    )
    assert p.returncode == 1
    assert p.stderr == "mana enrich: error: --runner dask needs prefect-dask: pip install 'mana[dask]'\n"
    assert _ids(root, "--recipe", "habits-dask") == []


def test_progress_says_what_it_waits_for(cat):
    _, _, tty = cat["runs"]["habits-tty"]
    first_wait = tty.find("starting Prefect (temporary local API)…")
    assert first_wait >= 0, repr(tty[:500])
    assert tty.find("enrich habits-tty", first_wait) > first_wait  # then the recipe's own bar
    assert "enrich 0/?" not in tty
    _, _, log = cat["runs"]["habits-pipe"]  # off a terminal: plain lines, no bar
    lines = [ln for ln in log.splitlines() if ln.strip()]
    assert lines[0].startswith("prefect: temporary local API (state in ")
    assert lines[1:3] == ["enrich habits-pipe 0/1", "enrich habits-pipe 1/1"]
    assert "\x1b" not in log


def test_enrich_tables_name_each_target_by_the_file_it_came_from(cat):
    _, out, _ = cat["runs"]["habits-pipe"]
    _plain(out)
    lines = out.splitlines()
    head = lines.index(next(ln for ln in lines if ln.startswith("target ")))
    assert lines[head].split() == ["target", "clip", "B'", "status", "fit", "residual", "length", "ratio", "foot",
                                   "slide", "verdict"]  # fmt: skip
    [target] = _ids(cat["root"], "--tag", "content:raise-up-left-hand", "--kind", "captured")
    name, clip, b_prime, status = lines[head + 1].split()[:4]
    assert (name, clip, status) == ("dataset-2_raise-up-left-hand_normal_001", target, "computed")
    assert b_prime == _ids(cat["root"], "--recipe", "habits-pipe")[0]


def test_enrich_ends_saying_where_its_report_went(cat):
    for name in ("habits-tty", "habits-pipe"):
        _, out, _ = cat["runs"][name]
        last = out.splitlines()[-1]
        assert last.startswith("report: "), out
        report = Path(last.removeprefix("report: "))
        assert report.is_file() and report.name == "index.html" and report.parent.parent == cat["root"] / "reports"
        assert report.parent.name.startswith(name)
        assert "<html" in report.read_text()[:200]
