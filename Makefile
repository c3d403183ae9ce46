# LatticeTwin: `make demo` runs the main job, `make test` the test suite.
# Both create .venv and install everything they need on a fresh machine.

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test check lint types bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/latticetwin demo --out out/demo
	$(BIN)/latticetwin evaluate --quick --out out/demo/evaluation

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

types: $(STAMP)
	$(BIN)/mypy

check: lint types test

bench: $(STAMP)
	$(BIN)/python bench/voxelise.py
	$(BIN)/python bench/bus.py
	$(BIN)/python bench/stability.py
	$(BIN)/python bench/fe.py
	$(BIN)/python bench/patterns.py
	$(BIN)/python bench/planner.py
	$(BIN)/python bench/evolver.py
	$(BIN)/python bench/twin.py
	$(BIN)/python bench/fleet.py
	$(BIN)/python bench/bridge.py
	$(BIN)/python bench/skins.py
	$(BIN)/python bench/load.py

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
