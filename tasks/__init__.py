"""Thin Prefect tasks over engine/ and catalog/ (the pipeline issue)."""
