# The two commands a new user runs on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
PIP := $(BIN)/python -m pip

.PHONY: demo demo-page test lint docs wheel startup bench tracking fuzz faults soak clean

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
	$(BIN)/ruff check src tests benchmarks examples tools docs/hooks fuzz faults
	$(BIN)/ruff format --check src tests benchmarks examples tools docs/hooks fuzz faults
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

# The suite; beside it, on the second core, the wheel check, then the property tests of the compiled
# kernels (marked "compiled") with every array access checked: NUMBA_BOUNDSCHECK=1 (those kernels get
# a cache of their own: robustik._kernel_cache). Both compile from an empty cache, so side by side
# they take about as long as the suite alone; their output is printed when the suite has finished.
test: lint docs $(CHROMIUM)
	@mkdir -p out
	@{ $(BIN)/python tools/check_wheel.py && \
	   NUMBA_BOUNDSCHECK=1 $(BIN)/python -m pytest -q -p no:cacheprovider -m compiled; \
	 } > out/test-beside.log 2>&1 & beside=$$!; \
	$(BIN)/python -m pytest -q -m "not compiled"; suite=$$?; \
	echo "--- the wheel check and the compiled property tests (out/test-beside.log) ---"; \
	wait $$beside; checks=$$?; cat out/test-beside.log; \
	test $$suite -eq 0 && test $$checks -eq 0

# Each fuzz target for FUZZ_SECONDS (make test runs them for a few seconds); corpora and findings in
# .fuzz/ (see fuzz/run.py).
FUZZ_SECONDS ?= 600
fuzz: $(VENV)/.test-installed
	$(BIN)/python fuzz/run.py --seconds $(FUZZ_SECONDS)

# Planted faults, each in a scratch copy (.faults/), and the tests that must catch them.
faults: $(VENV)/.test-installed
	$(BIN)/python faults/plant.py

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

# The compiled kernels are cached outside the tree (robustik._kernel_cache: ~/.cache/robustik on
# Linux, ROBUSTIK_CACHE_DIR to move it); this also drops caches an older version left in src/.
clean:
	rm -rf $(VENV) build dist out/site .pytest_cache .ruff_cache .mypy_cache .fuzz .faults
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
