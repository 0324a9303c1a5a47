# antfield: `make demo` and `make test` each create or reuse .venv/ and install the project.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# ArduPilot Rover SITL for the tests that drive the real autopilot (docs/mavlink.md,
# "Building SITL"): ARDUPILOT_SITL when set, else an ArduPilot build in ~/ardupilot,
# else an ardupilot/ardurover in a folder beside this checkout. Without one those tests
# are skipped.
ARDUPILOT_SITL ?= $(abspath $(firstword $(wildcard $(HOME)/ardupilot/build/sitl/bin/ardurover ../*/ardupilot/ardurover)))
export ARDUPILOT_SITL

.PHONY: demo test lint typecheck imports unit install clean

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (set PYTHON=...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/python -m tools.warmup
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/antfield demo

lint: $(STAMP)
	$(BIN)/ruff check stack robot_sim tools tests

typecheck: $(STAMP)
	$(BIN)/mypy stack robot_sim tools

imports: $(STAMP)
	$(BIN)/lint-imports --no-cache

unit: $(STAMP)
	$(BIN)/python -m pytest

test: lint typecheck imports unit

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache
