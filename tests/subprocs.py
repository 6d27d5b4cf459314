"""Real `mana` processes for the tests that start them: a clean environment, a log per
process, bounded waits, a teardown that ends every process and descendant started, and the
catalog of many targets they run on.

The ``procs`` fixture (conftest.py) gives each test its own :class:`Procs`.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest

from catalog.ingest import ingest
from catalog.store import Catalog
from engine.bvh import read_bvh, write_bvh
from engine.motion import Motion

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"
BIN = Path(sys.executable).parent
MANA = shutil.which("mana", path=str(BIN)) or "mana"
WAIT_S = 120.0  # no single wait is longer (a cold embedded Prefect start: ~30 s here)
RECIPE = ROOT / "recipes" / "style-elderly.toml"  # targets style:normal clips that are not walks
TARGET_CLIPS = ["run_normal", "wave-right-hand_normal", "raise-up-left-hand_normal",
                "raise-up-right-hand_normal", "walk-turn-left_normal"]  # fmt: skip
COPIES = 6  # perturbed copies of each: with the originals, 35 targets of RECIPE
N_TARGETS = len(TARGET_CLIPS) * (COPIES + 1)
N_SAMPLES = 22  # BVH files in data_samples/bandai


def child_env(**extra: str) -> dict[str, str]:
    """The parent's environment without any PREFECT_*, DASK_* or MANA_* setting and without a
    Prefect profile (mana follows the user's profile: none here, whatever
    ~/.prefect/profiles.toml says), plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_", "DASK_", "MANA_"))}
    env |= {"PYTHONPATH": str(ROOT), "PREFECT_SERVER_ANALYTICS_ENABLED": "false", "PYTHONUNBUFFERED": "1"}
    env["PREFECT_PROFILES_PATH"] = os.devnull
    return env | extra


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


def signal_group(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)  # start_new_session: the group id is the child's pid
    except (ProcessLookupError, PermissionError):
        pass


class Procs:
    """Subprocesses of one test, each in its own session, and every descendant seen; teardown
    ends whatever is left (psutil will not signal a pid that now names another process)."""

    def __init__(self, logs: Path):
        self.logs = logs
        self.started: list[tuple[subprocess.Popen, str]] = []
        self.family: dict[int, psutil.Process] = {}

    def start(self, name: str, args: list, env: dict, cwd: Path = ROOT) -> subprocess.Popen:
        """Start ``args`` with stdout and stderr in ``LOGS/name.out`` and ``.err``."""
        with open(self.logs / f"{name}.out", "w") as out, open(self.logs / f"{name}.err", "w") as err:
            p = subprocess.Popen(
                [str(a) for a in args], cwd=cwd, env=env, stdout=out, stderr=err, start_new_session=True
            )
        self.started.append((p, name))
        return p

    def descendants(self, p: subprocess.Popen) -> list[psutil.Process]:
        """``p``'s live descendants now (each also remembered for the teardown)."""
        try:
            kids = psutil.Process(p.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []
        for c in kids:
            self.family.setdefault(c.pid, c)
        return kids

    def note_family(self) -> None:
        """Remember every live descendant of every process started (dask workers start their
        own session, so the process group does not reach them)."""
        for p, _ in self.started:
            if p.poll() is None:
                self.descendants(p)

    def output(self, name: str) -> tuple[str, str]:
        return (self.logs / f"{name}.out").read_text(), (self.logs / f"{name}.err").read_text()

    def stop(self, p: subprocess.Popen, grace: float = 20.0) -> None:
        """SIGTERM the process group, then SIGKILL it if it has not ended within ``grace`` s."""
        if p.poll() is None:
            self.note_family()
            signal_group(p, signal.SIGTERM)
            try:
                p.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                signal_group(p, signal.SIGKILL)
                p.wait(timeout=WAIT_S)
        signal_group(p, signal.SIGKILL)  # stragglers left in the group (grandchildren)

    def wait(self, p: subprocess.Popen, name: str, timeout: float = WAIT_S) -> tuple[int, str, str]:
        """Wait for ``p`` (failing the test after ``timeout`` s): exit code, stdout, stderr."""
        try:
            rc = p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.stop(p)
            pytest.fail(f"{name} did not finish within {timeout:g} s:\n{self.output(name)[1][-3000:]}")
        return (rc, *self.output(name))

    def run(self, name: str, args: list, env: dict, timeout: float = WAIT_S) -> tuple[int, str, str]:
        """Start ``args`` and wait for it: exit code, stdout, stderr."""
        return self.wait(self.start(name, args, env), name, timeout)

    def json(self, p: subprocess.Popen, name: str, timeout: float = WAIT_S) -> dict:
        """Wait for a `mana ... --format json` process that must succeed; its JSON output."""
        rc, out, err = self.wait(p, name, timeout)
        assert rc == 0, f"{name} exited with {rc}:\n{err[-3000:]}"
        return json.loads(out)

    def close(self) -> None:
        for p, _ in reversed(self.started):
            self.stop(p)
        for c in self.family.values():  # descendants that left the group, by pid
            try:
                if c.is_running():
                    c.kill()
                    c.wait(timeout=WAIT_S)
            except psutil.Error:
                pass
