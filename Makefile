# Two entry points: `make demo` and `make test`. Both create .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP_RUN := $(VENV)/.installed-run
STAMP_DEV := $(VENV)/.installed-dev

.PHONY: demo test lint format bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP_RUN): pyproject.toml setup.py $(wildcard */_*_kernel.c */_kernel_*.h) | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[viz]'
	touch $@

$(STAMP_DEV): pyproject.toml setup.py $(wildcard */_*_kernel.c */_kernel_*.h) | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[viz,dev,secure]'
	touch $@ $(STAMP_RUN)

demo: $(STAMP_RUN)
	$(BIN)/swarm up

lint: $(STAMP_DEV)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint
	$(BIN)/python -m pytest -q --timeout=300 --durations=15

format: $(STAMP_DEV)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

bench: $(STAMP_DEV)
	$(BIN)/python benchmarks/bench_world.py
	$(BIN)/python benchmarks/bench_mission.py

clean:
	rm -rf $(VENV) runs .pytest_cache .hypothesis build $(wildcard */_*_kernel*.so)
