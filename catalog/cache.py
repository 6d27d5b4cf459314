"""A content-addressed cache of per-target results inside the catalog (``CAT/cache/results``).

Keys are derivation keys (recipe, parameters, engine version, input digests): never paths or
Prefect's hashing of arguments. A result is written the moment it is computed, atomically, so
a run killed mid-batch keeps everything it finished and a rerun recomputes only the rest.

The engine's failures are kept too (``<key>.failed``, the one-line reason): the engine is
deterministic, so the same inputs, parameters and engine version fail the same way, and a
nightly rerun should not spend engine time on them again.
"""

from __future__ import annotations

import json
import os
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# What reading an absent or damaged entry raises: either is a miss.
_UNREADABLE = (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile)


@dataclass(frozen=True)
class CachedResult:
    channels: np.ndarray  # (frames, channels) BVH values of B'
    frame_time: float
    diagnostics: dict


class ResultCache:
    def __init__(self, root: str | os.PathLike[str]):
        self.root = Path(root)

    def _path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.npz"

    def get(self, key: str) -> CachedResult | None:
        path = self._path(key)
        try:
            with np.load(path, allow_pickle=False) as z:
                return CachedResult(
                    channels=z["channels"],
                    frame_time=float(z["frame_time"]),
                    diagnostics=json.loads(str(z["diagnostics"])),
                )
        except _UNREADABLE:
            return None

    def channels(self, key: str) -> np.ndarray | None:
        """Only B' of a cached result (what a commit needs), or None as ``get``."""
        try:
            with np.load(self._path(key), allow_pickle=False) as z:
                return z["channels"]
        except _UNREADABLE:
            return None

    def put(self, key: str, result: CachedResult) -> None:
        def write(f) -> None:
            np.savez(
                f,
                channels=np.asarray(result.channels),
                frame_time=np.float64(result.frame_time),
                diagnostics=np.str_(json.dumps(result.diagnostics)),
            )

        self._write(self._path(key), write)
        self._failure_path(key).unlink(missing_ok=True)

    def _failure_path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.failed"

    def failure(self, key: str) -> str | None:
        """The reason the engine gave for this key's failure, if it failed before."""
        try:
            return self._failure_path(key).read_text(encoding="utf-8").strip() or None
        except OSError:
            return None

    def put_failure(self, key: str, reason: str) -> None:
        self._write(self._failure_path(key), lambda f: f.write(reason.encode("utf-8")))

    @staticmethod
    def _write(path: Path, write) -> None:
        """Write through a temporary file and a rename: a reader never sees half a file. Not
        fsynced: a killed process loses nothing written, and what a power cut could damage
        ``get`` reads as a miss (the catalog's own files are the ones made durable)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".tmp-{uuid.uuid4().hex}{path.suffix}")
        try:
            with open(tmp, "wb") as f:
                write(f)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    def __contains__(self, key: str) -> bool:
        return self._path(key).is_file()
