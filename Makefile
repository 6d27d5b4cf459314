# Two entry points on a fresh machine (Python >= 3.11 with pip): `make demo`, `make test`.
# Both create or refresh .venv from pyproject.toml first, and compile the engine's numba kernels.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# numba's kernels compiled into its on-disk cache (engine/compile.py), again when an engine file
# changes: the first analogy loads them instead of compiling (~30 s).
COMPILED := $(VENV)/.compiled
SAMPLES := data_samples/bandai
OUT := out/demo

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || { echo "mana needs Python >= 3.11 ($(PYTHON) is older)"; exit 1; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

$(COMPILED): $(STAMP) $(wildcard engine/*.py)
	$(BIN)/python -m engine.compile
	touch $(COMPILED)

demo: $(COMPILED)
	@echo "== the pipeline on data_samples/: catalog, recipe, query, export"
	$(BIN)/mana demo --catalog $(OUT)/catalog --export $(OUT)/export
	@echo "== a one-off analogy from files: walk normal : walk elderly :: run normal"
	$(BIN)/mana analogize $(SAMPLES)/dataset-2_walk_normal_001.bvh $(SAMPLES)/dataset-2_walk_elderly_001.bvh \
		$(SAMPLES)/dataset-2_run_normal_001.bvh -o $(OUT)/run_elderly.bvh --report $(OUT)/run_elderly.json
	@echo "== outputs in $(OUT)/"

# A worker per core; tests sharing a module's costly fixture stay on one (tests/conftest.py).
test: $(COMPILED)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -n auto --dist loadgroup

bench: $(COMPILED)
	$(BIN)/python bench/bench_analogize.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
