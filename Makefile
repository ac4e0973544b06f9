# The two commands a new user runs on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
PIP := $(BIN)/python -m pip

.PHONY: demo demo-page test lint docs wheel startup bench tracking clean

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

# Lint, format, the import contracts (pyproject's [tool.importlinter]) and the types (mypy, strict).
lint: $(VENV)/.test-installed
	$(BIN)/ruff check src tests benchmarks examples tools docs/hooks
	$(BIN)/ruff format --check src tests benchmarks examples tools docs/hooks
	$(BIN)/lint-imports
	$(BIN)/mypy

# The documentation site (mkdocs.yml), warnings as errors, into out/site.
docs: $(VENV)/.test-installed
	$(BIN)/mkdocs build --strict --quiet

# The sdist and the wheel; the wheel installed into a fresh venv outside the tree and the CLI run
# from it (tools/check_wheel.py; a few minutes: the kernels compile from an empty cache).
wheel: $(VENV)/.test-installed
	$(BIN)/python tools/check_wheel.py

# The demo's table and verdicts as a docs page (about a minute).
demo-page: $(VENV)/.demo-installed
	$(BIN)/robustik demo --no-gif --out out/demo-page --markdown docs/benchmarks/demo.md

# Cold and warm start-up times; writes docs/benchmarks/startup.md (a few minutes).
startup: $(VENV)/.test-installed
	$(BIN)/python benchmarks/bench_startup.py --markdown docs/benchmarks/startup.md

# The browser tests drive the system's Chromium (Playwright's own browser download is not used).
CHROMIUM ?= /usr/bin/chromium
$(CHROMIUM):
	apt-get update && apt-get install -y chromium

test: lint docs wheel $(CHROMIUM)
	$(BIN)/python -m pytest -q

bench: $(VENV)/.test-installed
	$(BIN)/python benchmarks/bench_kinematics.py

# The held-out tracking evaluation beside pink and mink (about a minute); writes docs/tracking.md.
tracking: $(VENV)/.bench-installed
	$(BIN)/python benchmarks/bench_tracking.py --peers pink,pink-noposture,mink \
		--markdown docs/tracking.md --json out/tracking.json

# Also drops the compiled-kernel caches (importing robustik drops them by itself when a module with
# kernels has changed, since numba keys a cache on its own source file only: robustik._kernel_cache).
clean:
	rm -rf $(VENV) build dist out/site .pytest_cache .ruff_cache .mypy_cache
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
