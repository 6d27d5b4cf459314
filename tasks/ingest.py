"""Prefect task for ingest: parse a chunk of files (the commit stays with the flow's single writer)."""

from __future__ import annotations

from pathlib import Path

from prefect import task
from prefect.cache_policies import NO_CACHE

from catalog.ingest import parse_files


@task(name="parse-bvh", cache_policy=NO_CACHE)
def parse_chunk(paths: list[str]):
    return parse_files([Path(p) for p in paths])
