# dualres: `make demo` (the whole pipeline on sample_logs/) and `make test` (lint, types, tests).
SHELL := /bin/bash
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: setup demo test lint typecheck pytest bench clean reproduce

setup:
	@bash scripts/setup.sh

demo: setup
	@bash scripts/demo.sh

lint: setup
	$(BIN)/ruff check dualres_data annotate train viz tests bench
	$(BIN)/ruff format --check dualres_data annotate train viz tests bench

typecheck: setup
	$(BIN)/mypy

pytest: setup
	$(BIN)/pytest

test: lint typecheck pytest

reproduce: setup
	@bash scripts/reproduce.sh

bench: setup
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf demo_out .pytest_cache .mypy_cache .ruff_cache
