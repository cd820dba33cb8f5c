# Horizon Nav: the commands a developer and CI run. `make help` lists them.
SHELL := /bin/bash
.DEFAULT_GOAL := help
UV ?= $(shell command -v uv 2>/dev/null || echo $(HOME)/.local/bin/uv)
RUN := $(UV) run --frozen
export HORIZON_NAV_DATA ?= $(abspath ../shared/data)

.PHONY: help setup demo test lint typecheck pytest bench clean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

setup: ## install uv (if missing) and the locked Python environment
	@command -v uv >/dev/null 2>&1 || [ -x "$(HOME)/.local/bin/uv" ] || { \
	  python3 -m pip --version >/dev/null 2>&1 || { \
	    echo "installing pip (Debian: python3-pip) to get uv"; \
	    if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq python3-pip; \
	    else sudo apt-get install -y -qq python3-pip; fi; }; \
	  python3 -m pip install --user --quiet uv 2>/dev/null || \
	  python3 -m pip install --user --quiet --break-system-packages uv; }
	$(UV) sync --frozen

demo: setup ## the main job: built-in terrain -> horizon prediction -> plots in demo_out/
	$(RUN) horizon-nav demo --out demo_out

test: setup lint typecheck pytest ## everything CI checks

lint: setup ## ruff (style, imports, the core layer's banned imports)
	$(RUN) ruff check device tests
	$(RUN) ruff format --check device tests

typecheck: setup ## mypy --strict on horizon_nav.core
	$(RUN) mypy

pytest: setup ## the test suite (real data from $$HORIZON_NAV_DATA)
	$(RUN) python -m horizon_nav.core.kernels.warmup  # compile once, before parallel workers
	$(RUN) pytest -n 2 --durations=10

bench: setup ## benchmarks -> BENCHMARKS.md
	$(RUN) horizon-nav bench --out BENCHMARKS.md

clean: ## remove caches and outputs
	rm -rf demo_out .pytest_cache .ruff_cache .mypy_cache
	find device tests -name __pycache__ -type d -prune -exec rm -rf {} +
