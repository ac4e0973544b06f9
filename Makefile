# The two commands a new user runs on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
PIP := $(BIN)/python -m pip

.PHONY: demo test lint bench tracking soak clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

# Stamps record which extras were installed, so a second run is quick.
$(VENV)/.demo-installed: pyproject.toml | $(BIN)/python
	$(PIP) install --quiet -e ".[urdf,viz,mjcf]"
	touch $@

$(VENV)/.test-installed: pyproject.toml | $(BIN)/python
	$(PIP) install --quiet -e ".[test,viz]"
	touch $@

$(VENV)/.bench-installed: pyproject.toml | $(BIN)/python
	$(PIP) install --quiet -e ".[test,viz,bench]"
	touch $@

demo: $(VENV)/.demo-installed
	$(BIN)/robustik demo

lint: $(VENV)/.test-installed
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

# The browser tests drive the system's Chromium (Playwright's own browser download is not used).
CHROMIUM ?= /usr/bin/chromium
$(CHROMIUM):
	apt-get update && apt-get install -y chromium

test: lint $(CHROMIUM)
	$(BIN)/python -m pytest -q

bench: $(VENV)/.test-installed
	$(BIN)/python benchmarks/bench_kinematics.py

# The held-out tracking evaluation beside pink and mink (about a minute); writes docs/tracking.md.
tracking: $(VENV)/.bench-installed
	$(BIN)/python benchmarks/bench_tracking.py --peers pink,pink-noposture,mink \
		--markdown docs/tracking.md --json out/tracking.json

# The teleoperation server for 10 minutes at 1 kHz with hostile packets and client restarts; writes
# docs/soak.md (memory, latency, counters) and fails if a check fails.
soak: $(VENV)/.test-installed
	$(BIN)/python benchmarks/soak_server.py --minutes 10 --markdown docs/soak.md

# Also drops the compiled-kernel caches (importing robustik drops them by itself when a module with
# kernels has changed, since numba keys a cache on its own source file only: robustik._kernel_cache).
clean:
	rm -rf $(VENV) build dist .pytest_cache .ruff_cache
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
