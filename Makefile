# Two entry points on a fresh machine (Python >= 3.11 with pip): `make demo`, `make test`.
# Both create or refresh .venv from pyproject.toml first.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SAMPLES := data_samples/bandai
OUT := out/demo

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || { echo "mana needs Python >= 3.11 ($(PYTHON) is older)"; exit 1; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	@echo "== the pipeline on data_samples/: catalog, recipe, query, export"
	$(BIN)/mana demo --catalog $(OUT)/catalog --export $(OUT)/export
	@echo "== a one-off analogy from files: walk normal : walk elderly :: run normal"
	$(BIN)/mana analogize $(SAMPLES)/dataset-2_walk_normal_001.bvh $(SAMPLES)/dataset-2_walk_elderly_001.bvh \
		$(SAMPLES)/dataset-2_run_normal_001.bvh -o $(OUT)/run_elderly.bvh --report $(OUT)/run_elderly.json
	@echo "== outputs in $(OUT)/"

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python bench/bench_analogize.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
