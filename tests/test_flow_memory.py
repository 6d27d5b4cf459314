"""The flow process gives back what a committed batch freed (``flows.scheduler.release``): its
memory stays flat over thousands of batches (bench/RESULTS.md, "Enrich pipeline")."""

from __future__ import annotations

import subprocess
import sys

import pytest
from subprocs import WAIT_S, child_env

# In a fresh Python, so that nothing else shares its heap: 128 MiB in blocks under glibc's
# mmap threshold, all freed but the last (which pins the heap's top, so that free() alone
# cannot shrink it), then the RSS before and after the call.
HELD_FREE = """
import pyarrow  # loaded in every flow process: its own libraries are not what is measured
from flows.scheduler import give_back_freed_memory
def rss():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1]) // 1024
blocks = [bytearray(64 * 1024) for _ in range(2048)]
keep = blocks[-1]
del blocks
before = rss()
give_back_freed_memory()
print(before, rss())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim, Linux only")
def test_memory_freed_but_held_by_the_allocator_goes_back_to_the_system():
    done = subprocess.run(
        [sys.executable, "-c", HELD_FREE], env=child_env(), capture_output=True, text=True, timeout=WAIT_S
    )
    assert done.returncode == 0, done.stderr
    before, after = map(int, done.stdout.split())
    assert before >= 128, before  # the freed blocks were still resident
    assert before - after >= 100, (before, after)
