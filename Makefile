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
	@mkdir -p $(OUT)
	@echo "== walk normal : walk elderly :: run normal -> elderly run"
	$(BIN)/mana analogize $(SAMPLES)/dataset-2_walk_normal_001.bvh $(SAMPLES)/dataset-2_walk_elderly_001.bvh \
		$(SAMPLES)/dataset-2_run_normal_001.bvh -o $(OUT)/run_elderly.bvh --report $(OUT)/run_elderly.json
	@echo "== same style, keeping B's own path: turning walk -> elderly turning walk"
	$(BIN)/mana analogize $(SAMPLES)/dataset-2_walk_normal_001.bvh $(SAMPLES)/dataset-2_walk_elderly_001.bvh \
		$(SAMPLES)/dataset-2_walk-turn-left_normal_001.bvh --root keep \
		-o $(OUT)/walk-turn-left_elderly.bvh --report $(OUT)/walk-turn-left_elderly.json
	@echo "== outputs in $(OUT)/:"; ls -1 $(OUT)

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python bench/bench_analogize.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
