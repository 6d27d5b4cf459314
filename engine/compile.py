"""Compile the engine's numba kernels into numba's on-disk cache, before anyone waits for them.

    python -m engine.compile      # `make` runs it after installing (the Makefile's $(COMPILED) rule)

Each kernel is called once on tiny inputs with the argument types the engine passes it, so numba
compiles it (or finds it already cached) and saves the machine code. A later process — a
``mana`` command, a process-pool worker, a dask worker — then loads it instead of compiling:
without this the first analogy on a fresh clone took 9× the CPU of the second (bench/RESULTS.md,
"Cold start").
Which calls: :func:`engine.align.dtw` at each of ``CONSTANT_SLOPES`` (a kernel each) and at one
other slope (the kernel every other slope shares), :func:`engine.align.plain_dtw` (the score's
alignment), the model's banded solve and the IK's leg solve. Slopes above 64 (int16
backpointers; analogies stop at ``examples.MAX_WIDENED_SLOPE`` = 32) are left to compile on first use.

Where numba keeps the cache, and so where this must have run for a process to find it:

- ``NUMBA_CACHE_DIR`` if set, in a folder named after the source folder's path (the same
  variable must be set for the warm-up and for the processes that use it);
- else ``__pycache__`` beside each source file (``engine/__pycache__``), when that is writable:
  an editable install (``make``, ``pip install -e .``) or a venv the user owns;
- else the user's own cache (``~/.cache/numba``): a read-only tree, or one installed by
  another user, so each user runs this once, or points ``NUMBA_CACHE_DIR`` at a shared folder.

An entry is valid for the source file's content (numba hashes it), the numba version and this
CPU: after an edit of ``engine/align.py`` (or a ``git pull`` that changes it) the next call
compiles that file's kernels again, and running this again does it ahead. A dask worker on
another machine compiles for its own CPU unless this has run there.
"""

from __future__ import annotations

import argparse
import sys
import time

__all__ = ["cache_stats", "dispatchers", "warm"]


def warm(parallel: bool = False) -> dict[str, dict[str, int]]:
    """Call every kernel once, on tiny inputs, with the argument types the engine uses; returns
    :func:`cache_stats` of the work (summed over the processes that did it).

    ``parallel``: the model's and the IK's kernels in a second (spawned) process, at the same
    time as the alignment's (numba compiles on one core; the two groups write different cache
    files, so neither overwrites the other's index)."""
    if not parallel:
        _warm_align()
        _warm_fit_and_ik()
        return cache_stats()
    import concurrent.futures
    import multiprocessing

    with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        other = pool.submit(_warm_fit_and_ik)
        _warm_align()
        theirs = other.result()
    ours = cache_stats()
    return {n: {k: ours[n][k] + theirs[n][k] for k in ours[n]} for n in ours}


def _warm_align() -> None:
    import numpy as np

    from . import align

    rng = np.random.default_rng(0)
    x, y = rng.standard_normal((12, 3)), rng.standard_normal((9, 3))
    for slope in (*align.CONSTANT_SLOPES, max(align.CONSTANT_SLOPES) + 1):
        align.dtw(x, y, slope=slope)
    align.plain_dtw(x, y)


def _warm_fit_and_ik() -> dict[str, dict[str, int]]:
    import numpy as np

    from . import ik, model

    rng = np.random.default_rng(0)
    model.fit([rng.standard_normal((12, 3))], [rng.standard_normal((12, 3))])
    m, q = 3, 2
    ik.solve_legs(
        np.broadcast_to(np.eye(3), (m, 3, 3)).copy(),  # parent_rot
        np.zeros((m, 3)),  # hip_pos
        np.broadcast_to(np.eye(3), (m, 3, 3, 3)).copy(),  # rot0
        np.tile([0.0, -40.0, 0.0], (m, 1)),  # t_knee
        np.tile([0.0, -40.0, 0.0], (m, 1)),  # t_ankle
        np.zeros((m, q, 3)),  # t_points
        np.tile([1.0, -75.0, 5.0], (m, q, 1)),  # targets
        np.ones((m, q, 3)),  # weights
        np.eye(9),  # lam
        np.arange(m, dtype=np.int64) - 1,  # previous
        5,  # iterations
        0.2,  # max_step
        1,  # up
        1.0,  # below
    )
    return cache_stats()


def dispatchers() -> dict[str, object]:
    """Every numba dispatcher of the engine by name: those of each of its modules (imported for
    it), and the constant-slope DTW kernels :func:`warm` makes (``align.dtw_kernel(2)``)."""
    import importlib
    import pkgutil

    import numba.core.dispatcher

    from . import __path__ as package_path
    from . import align

    out: dict[str, object] = {}
    for info in pkgutil.iter_modules(package_path):
        mod = importlib.import_module(f"{__package__}.{info.name}")
        for name, obj in vars(mod).items():
            if isinstance(obj, numba.core.dispatcher.Dispatcher) and obj.py_func.__module__ == mod.__name__:
                out[f"{info.name}.{name}"] = obj
    for slope in align.CONSTANT_SLOPES:
        out[f"align.dtw_kernel({slope - 1})"] = align.dtw_kernel(slope - 1)
    return out


def cache_stats() -> dict[str, dict[str, int]]:
    """Per dispatcher, the signatures this process loaded from numba's cache (``hits``) and
    compiled because the cache had none (``misses``), from numba's ``dispatcher.stats``."""
    out = {}
    for name, d in dispatchers().items():
        s = d.stats
        out[name] = {"hits": sum(s.cache_hits.values()), "misses": sum(s.cache_misses.values())}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m engine.compile", description=__doc__.split("\n\n")[0])
    p.parse_args(argv)
    t0 = time.perf_counter()
    stats = warm(parallel=True)
    seconds = time.perf_counter() - t0
    compiled = sorted(n for n, s in stats.items() if s["misses"])
    loaded = sum(s["hits"] for s in stats.values())
    where = {d.stats.cache_path for d in dispatchers().values()}
    print(
        f"numba kernels: {len(compiled)} compiled ({', '.join(compiled) or 'none'}), {loaded} loaded from the"
        f" cache, {seconds:.1f} s; cache in {', '.join(sorted(where))}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
