"""Real `mana` processes for the tests that start them: a clean environment, a log per
process, bounded waits, and a teardown that ends every process and descendant started.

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

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
MANA = shutil.which("mana", path=str(BIN)) or "mana"
WAIT_S = 120.0  # no single wait is longer (a cold embedded Prefect start: ~30 s here)


def child_env(**extra: str) -> dict[str, str]:
    """The parent's environment without any PREFECT_*, DASK_* or MANA_* setting and without a
    Prefect profile (mana follows the user's profile: none here, whatever
    ~/.prefect/profiles.toml says), plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_", "DASK_", "MANA_"))}
    env |= {"PYTHONPATH": str(ROOT), "PREFECT_SERVER_ANALYTICS_ENABLED": "false", "PYTHONUNBUFFERED": "1"}
    env["PREFECT_PROFILES_PATH"] = os.devnull
    return env | extra


def signal_group(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)  # start_new_session: the group id is the child's pid
    except (ProcessLookupError, PermissionError):
        pass


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Procs:
    """Subprocesses of one test, each in its own session, and every descendant seen; teardown
    ends whatever is left (psutil will not signal a pid that now names another process)."""

    def __init__(self, logs: Path):
        self.logs = logs
        self.started: list[tuple[subprocess.Popen, str]] = []
        self.family: dict[int, psutil.Process] = {}

    def start(self, name: str, args: list, env: dict, cwd: Path = ROOT, ctrl_c: bool = False) -> subprocess.Popen:
        """Start ``args`` with stdout and stderr in ``LOGS/name.out`` and ``.err``. ``ctrl_c``: with
        SIGINT's default action, as a shell starts a foreground job (a test run in the background
        of a script inherits SIGINT ignored, and would pass that on)."""
        with open(self.logs / f"{name}.out", "w") as out, open(self.logs / f"{name}.err", "w") as err:
            p = subprocess.Popen(
                [str(a) for a in args],
                cwd=cwd,
                env=env,
                stdout=out,
                stderr=err,
                start_new_session=True,
                preexec_fn=_default_sigint if ctrl_c else None,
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
