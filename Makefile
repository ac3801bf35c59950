# dualres: `make demo` (the whole pipeline on sample_logs/) and `make test` (lint, types, tests);
# `make screenshot` regenerates the README picture.
SHELL := /bin/bash
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: setup demo test lint typecheck pytest bench screenshot clean reproduce reproduce-dagger

setup:
	@bash scripts/setup.sh

demo: setup
	@bash scripts/demo.sh

lint: setup
	$(BIN)/ruff check dualres dualres_data sim annotate export validate train viz lerobot_bridge policy tests bench scripts experiments docs/robot_loop.py
	$(BIN)/ruff format --check dualres dualres_data sim annotate export validate train viz lerobot_bridge policy tests bench scripts experiments docs/robot_loop.py

# plain mypy over the packages under their import names (dualres.data, ...), read through the
# committed symlink tree typecheck/dualres/ (pyproject.toml, [tool.mypy])
typecheck: setup
	$(BIN)/mypy

# one line per test file as it runs, with the count of tests done ("tests/x.py .... [120/611]"):
# -v cancels pyproject's -q, so a person watching sees which file runs and how far it is
pytest: setup
	$(BIN)/pytest -v -o console_output_style=count

test: lint typecheck pytest

# models/proposed/ from nothing into reproduce_out/, then the DAgger runs from that rebuild
# (scripts/reproduce_dagger.sh); reproduce-dagger: the DAgger runs from the committed models/proposed/
reproduce: setup
	@bash scripts/reproduce.sh
	@BASE="$${WORK:-reproduce_out}/run" bash scripts/reproduce_dagger.sh

reproduce-dagger: setup
	@bash scripts/reproduce_dagger.sh

bench: setup
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# docs/img/viz_screenshot.png: dualres-viz's view of a sample log in headless Chromium
# (needs chromium: apt-get install -y chromium); prints the facts the README caption states
screenshot: setup
	$(BIN)/python docs/make_screenshot.py sample_logs/episode_000003.mcap -o docs/img/viz_screenshot.png

clean:
	rm -rf demo_out .pytest_cache .mypy_cache .ruff_cache
