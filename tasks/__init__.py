"""Thin Prefect tasks over engine/ and catalog/: the logic is there, tested without Prefect."""
