# Everything a fresh machine needs, from the system Python only.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PYTEST_ARGS ?= -n 2

.PHONY: test check paper results bench docs clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Reinstall only when the package metadata changes. --no-compile: pip would byte-compile every
# file of every installed package (most of the install's CPU time); Python compiles the modules a
# process actually imports on their first import instead.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -e ".[test]"
	touch $(STAMP)

# The whole suite, as CI runs it; --durations=25 lists where the time went.
test: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS) --durations=25

# The edit loop: ruff (pyproject.toml's rules and import order), then every test not marked slow.
# Reruns read compiled programs back from the persistent compilation cache in .pytest_cache/ (see
# tests/conftest.py).
check: $(STAMP)
	$(BIN)/python -m ruff check .
	$(BIN)/python -m pytest $(PYTEST_ARGS) -m "not slow"

paper: $(STAMP)
	$(BIN)/python -m experiments.paper $(ARGS)

# Every study's default run in turn into results/<study>/ (each resumes from its checkpoints, so
# a killed run continues), the expected time printed first, then the pages and the findings.
results: $(STAMP)
	$(BIN)/python docs/results.py $(ARGS)

BENCH_STAMP := $(VENV)/.installed-bench

$(BENCH_STAMP): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet --no-compile -e ".[test,bench]"
	touch $(BENCH_STAMP)

bench: $(STAMP) $(BENCH_STAMP)
	$(BIN)/python -m benchmarks.env_throughput
	$(BIN)/python -m benchmarks.train_throughput
	$(BIN)/python -m benchmarks.compiled_baseline $(BENCH_ARGS)

# The site in site/: experiment pages regenerated from results/<study>/REPORT.md where a run
# left one (docs/build_experiment_pages.py), then a strict build (a broken link fails).
docs: $(STAMP)
	@if ls results/*/REPORT.md >/dev/null 2>&1; then $(BIN)/python docs/build_experiment_pages.py; fi
	NO_MKDOCS_2_WARNING=1 $(BIN)/python -m mkdocs build --strict

clean:
	rm -rf $(VENV) results site .pytest_cache .hypothesis
