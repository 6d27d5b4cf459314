"""Every command that writes a path the user names writes a regular file (or a folder of
them) and nothing else: a FIFO, a device, a folder where a file goes, a link out of its
folder and any path inside a catalog are refused in one line and left as they were
(catalog/files.py). Through the real CLI, on a real catalog."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from catalogs import BANDAI, sample_catalog
from test_hostile import _mana, _one_line_error, _tree

from catalog.export import export_name
from catalog.files import PathRefused, atomic_output, check_output

A, AP, B = (BANDAI / f"dataset-2_{x}_001.bvh" for x in ("walk_normal", "walk_elderly", "run_normal"))


@pytest.fixture(scope="module")
def cat(tmp_path_factory):
    """A catalog of one clip, and that clip's id."""
    c = sample_catalog(tmp_path_factory.mktemp("outputs"), ["walk_normal_001"])
    return c, c.table().column("clip_id")[0].as_py()


# What each writing command is given; OUT is the path under test, CAT the catalog, ID its clip.
FILE_COMMANDS = {
    "analogize": (".bvh", ["analogize", A, AP, B, "-o", "OUT"]),
    "analogize --report": (".json", ["analogize", A, AP, B, "-o", "TMP/b_prime.bvh", "--report", "OUT"]),
    "preview": (".png", ["preview", A, "-o", "OUT"]),
    "plot-dof": (".png", ["plot-dof", A, AP, B, "--dof", "Hips.Xrotation", "-o", "OUT"]),
}
# A report is a folder (index.html and clips/, viz/report.py).
REPORT_COMMANDS = {
    "report-files": ["report-files", A, AP, B, "-o", "OUT"],
    "report": ["report", "--catalog", "CAT", "-o", "OUT"],
}
FOLDER_COMMANDS = {
    "export": ["export", "--catalog", "CAT", "ID", "-o", "OUT"],
    "demo": ["demo", "--catalog", "TMP/demo-cat", "--export", "OUT"],
    **REPORT_COMMANDS,
}


def _state(path: Path) -> tuple:
    """What is at ``path``: its type and, for a file, its bytes; for a link, where it points;
    for a folder, its files."""
    st = path.lstat()
    if stat.S_ISLNK(st.st_mode):
        return ("link", os.readlink(path), path.resolve().read_bytes())
    if stat.S_ISDIR(st.st_mode):
        return ("folder", _tree(path))
    if stat.S_ISREG(st.st_mode):
        return ("file", path.read_bytes())
    return (stat.S_IFMT(st.st_mode), st.st_rdev)


def _target(kind: str, tmp_path: Path, cat_root: Path, suffix: str) -> tuple[Path, str]:
    """A path of ``kind`` in ``tmp_path`` (or the catalog) and what the refusal must say."""
    out = tmp_path / f"target{suffix}"
    if kind == "FIFO":
        os.mkfifo(out)
        return out, "is a FIFO, not a regular file"
    if kind == "folder":
        out.mkdir()
        (out / "keep.txt").write_text("mine")
        return out, "is a folder, not a regular file"
    if kind == "device":
        try:  # a null device of the test's own: as root only
            os.mknod(out, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        except PermissionError:
            pytest.skip("making a device needs root")
        return out, "is a character device, not a regular file"
    if kind == "link outside":
        elsewhere = tmp_path / "elsewhere"
        elsewhere.mkdir()
        (elsewhere / "precious.txt").write_text("years of work")
        out.symlink_to(elsewhere / "precious.txt")
        return out, "outside its folder"
    assert kind == "inside a catalog"
    return cat_root / "reports" / f"mine{suffix}", f"is inside the mana catalog {cat_root}"


def _args(template: list, out: Path, tmp_path: Path, cat) -> list[str]:
    c, clip = cat
    subs = {"OUT": str(out), "CAT": str(c.root), "ID": clip}
    return [subs.get(str(a), str(a).replace("TMP", str(tmp_path))) for a in template]


@pytest.mark.parametrize("kind", ["FIFO", "folder", "device", "link outside", "inside a catalog"])
@pytest.mark.parametrize("command", list(FILE_COMMANDS))
def test_a_file_output_is_a_regular_file_or_nothing(cat, tmp_path, command, kind):
    suffix, template = FILE_COMMANDS[command]
    out, why = _target(kind, tmp_path, cat[0].root, suffix)
    before = _state(out) if kind != "inside a catalog" else None
    before_cat = _tree(cat[0].root)
    line = _one_line_error(_mana(*_args(template, out, tmp_path, cat)), command.split()[0])
    assert str(out) in line and why in line, line
    if before is not None:
        assert _state(out) == before, "the refused path changed"
    else:
        assert not out.exists()
    assert _tree(cat[0].root) == before_cat, "the catalog changed"
    assert not (tmp_path / "b_prime.bvh").exists(), "work was done for a refused output"


@pytest.mark.parametrize("kind", ["FIFO", "file", "inside a catalog"])
@pytest.mark.parametrize("command", list(FOLDER_COMMANDS))
def test_a_folder_output_is_a_folder_outside_every_catalog(cat, tmp_path, command, kind):
    c, _ = cat
    if kind == "FIFO":
        out, why = tmp_path / "exports", "is a FIFO, not a folder"
        os.mkfifo(out)
    elif kind == "file":
        out, why = tmp_path / "exports", "is a file, not a folder"
        out.write_text("mine")
    else:
        out, why = c.root / "index", f"is inside the mana catalog {c.root}"
    before, before_cat = _state(out), _tree(c.root)
    line = _one_line_error(_mana(*_args(FOLDER_COMMANDS[command], out, tmp_path, cat)), command)
    assert str(out) in line and why in line, line
    assert _state(out) == before and _tree(c.root) == before_cat
    assert not (tmp_path / "demo-cat").exists(), "the demo made its catalog for a refused --export"


@pytest.mark.parametrize("command", list(REPORT_COMMANDS))
def test_a_report_replaces_no_folder_of_someone_elses(cat, tmp_path, command):
    c, _ = cat
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    line = _one_line_error(_mana(*_args(REPORT_COMMANDS[command], out, tmp_path, cat)), command)
    assert str(out) in line and "is a folder with files of its own, not a report" in line, line
    assert [p.name for p in out.iterdir()] == ["notes.txt"] and (out / "notes.txt").read_text() == "mine"
    assert [p.name for p in tmp_path.iterdir()] == ["mine"], "a temporary folder was left"


def test_export_writes_only_regular_files_in_its_folder(cat, tmp_path):
    c, clip = cat
    name = export_name(c.row(clip))
    out = tmp_path / "exports"
    out.mkdir()
    os.mkfifo(out / name)  # where the clip's file would go
    line = _one_line_error(_mana("export", "--catalog", c.root, clip, "-o", out), "export")
    assert f"{out / name}: is a FIFO, not a regular file" in line
    assert stat.S_ISFIFO((out / name).lstat().st_mode) and sorted(p.name for p in out.iterdir()) == [name]
    # A link to a file in the same folder is written through: the link stays, its file is the clip.
    (out / name).unlink()
    (out / "latest.bvh").write_text("old")
    (out / name).symlink_to("latest.bvh")
    p = _mana("export", "--catalog", c.root, clip, "-o", out)
    assert p.returncode == 0, p.stderr
    assert os.readlink(out / name) == "latest.bvh"
    assert (out / "latest.bvh").read_text().startswith("HIERARCHY\nROOT ")
    assert sorted(p.name for p in out.iterdir()) == sorted([name, "latest.bvh"]), "a temporary file was left"


def test_atomic_output_keeps_the_old_file_when_writing_fails(tmp_path):
    out = tmp_path / "new" / "result.json"
    with atomic_output(out) as f:
        f.write("first\n")
    with pytest.raises(RuntimeError), atomic_output(out) as f:
        f.write("half")
        raise RuntimeError("the writer died")
    assert out.read_text() == "first\n" and [p.name for p in out.parent.iterdir()] == ["result.json"]
    assert check_output(out) == out and check_output(tmp_path / "none" / "x.png") == tmp_path / "none" / "x.png"
    with pytest.raises(PathRefused, match="is a file, not a folder"):
        check_output(out, folder=True)
