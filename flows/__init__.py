"""Prefect flows: enrich and nightly (orchestration only; see README.md, "The pipeline").

A run from the command line: ``command`` (its one owner, start to end), ``prefect_env`` (which
Prefect API, and Prefect's set-up), ``local_api`` (the temporary API), ``runners`` (the task
runner). The flows: ``enrich`` (the pipeline: plan, batches, commit, publish), ``scheduler``
(batches in flight, and the registries of this process), ``names`` and ``publish`` (what a run
is called and says on the server). Ingest has no flow: `mana ingest` parses in a process pool
(``catalog.ingest``), without Prefect, whose temporary API alone costs more than the ingest.
"""
