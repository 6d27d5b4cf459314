"""Prefect flows: ingest, enrich and nightly (orchestration only; see README.md, "The pipeline")."""
