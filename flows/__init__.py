"""Prefect flows (the pipeline issue)."""
