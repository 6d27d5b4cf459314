"""The ingest flow: parse chunks of files in parallel tasks; the flow commits (single writer)."""

from __future__ import annotations

from prefect import flow
from prefect.futures import as_completed

from catalog import Catalog
from catalog.ingest import IngestSink, scan
from tasks.ingest import parse_chunk

CHUNK = 16


@flow(name="ingest")
def ingest(catalog: str, folders: list[str], tags: list[str] | None = None, label_pattern: str | None = None) -> dict:
    cat = Catalog.create(catalog)
    sink = IngestSink(cat, tags or [], label_pattern)  # checks tags and pattern before any work
    found = scan(folders)
    sink.label(found)  # a pattern that cannot match a name fails here, before any commit
    paths = [str(p) for p in found]
    chunks = [paths[i : i + CHUNK] for i in range(0, len(paths), CHUNK)]
    for fut in as_completed(parse_chunk.map(chunks) if chunks else []):
        for parsed in fut.result():
            sink.add(*parsed)
    sink.flush()
    r = sink.report
    return {
        "added": len(r.added),
        "already_present": r.already_present,
        "failed": len(r.failed),
        "failures": [{"path": p, "reason": why} for p, why in r.failed],
        "clips": r.added,
    }
