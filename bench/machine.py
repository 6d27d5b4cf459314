"""What every benchmark script shares: the CPU's name, and replacing its section of RESULTS.md."""

from __future__ import annotations

import platform
import re
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (else what ``platform`` knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown cpu"


def write_section(heading: str, text: str) -> None:
    """Replace the section under ``heading`` (a ``## `` line) of RESULTS.md, or append it."""
    old = RESULTS.read_text() if RESULTS.exists() else "# Benchmark results\n"
    pattern = re.compile(rf"^{re.escape(heading)}\n.*?(?=^## |\Z)", re.S | re.M)
    section = f"{heading}\n\n{text.rstrip()}\n\n"
    new = pattern.sub(lambda _: section, old) if pattern.search(old) else old.rstrip() + "\n\n" + section
    RESULTS.write_text(new.rstrip() + "\n")


def publish(heading: str, text: str, write: bool) -> None:
    """Print a benchmark's section and, with ``write``, put it into RESULTS.md under ``heading``."""
    print(text)
    if write:
        write_section(heading, text)
        print(f"\nwrote {RESULTS}", file=sys.stderr)
