"""The run-time folders of a catalog: the enrich runs' records and reports, and the homes of
the Prefect APIs a command starts for it (catalog/README.md, the layout). They sit beside the
clips but are not clip storage: nothing here is committed, and fsck reads them only to know
what a live run may still write."""

from __future__ import annotations

import os
from pathlib import Path

from .atomic import atomic_write
from .errors import CatalogError


class RunFolders:
    """``CAT/runs/``, ``CAT/reports/``, ``CAT/.prefect/`` and ``CAT/.prefect-server/``."""

    def __init__(self, root: str | os.PathLike[str]):
        self.root = Path(root)

    @property
    def runs_dir(self) -> Path:
        """``CAT/runs/``: one JSON record per enrich run (``catalog/runs.py``)."""
        return self.root / "runs"

    @property
    def reports_dir(self) -> Path:
        """``CAT/reports/``: the runs' HTML reports."""
        return self.root / "reports"

    @property
    def prefect_home(self) -> Path:
        """``CAT/.prefect/``: the state of Prefect's temporary local API, when no server is
        configured (README.md, "The pipeline")."""
        return self.root.resolve() / ".prefect"

    @property
    def prefect_server_home(self) -> Path:
        """``CAT/.prefect-server/``: the state of the server ``mana serve`` starts itself."""
        return self.root.resolve() / ".prefect-server"

    def run_record_paths(self) -> list[Path]:
        """The committed run records (never a writer's temporary file), by file name."""
        return sorted(p for p in self.runs_dir.glob("*.json") if not p.name.startswith("."))

    def write_run_record(self, run_id: str, text: str) -> Path:
        """Write (or replace) ``CAT/runs/<run_id>.json`` atomically; ``run_id`` is checked to be
        a file name of letters, digits and ``-`` (a record is named by it)."""
        if not (run_id and run_id.isascii() and run_id.replace("-", "").isalnum()):
            raise CatalogError(f"run id {run_id!r}: a run id is ASCII letters, digits and '-'")
        self.runs_dir.mkdir(exist_ok=True)
        path = self.runs_dir / f"{run_id}.json"
        atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))
        return path
