# Two commands: `make run` and `make test` (and `make docs`, the documentation site). Each builds .venv from the
# lock of the Python it runs (requirements/pyX.Y.lock) on first use, installs the package into it, then does its job.
# `make test-all` runs the suite on every supported Python line (3.11 and 3.13), each in a venv of its own.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PY_LINE := $(shell $(PYTHON) -c 'import sys; print("%d.%d" % sys.version_info[:2])')
LOCK := requirements/py$(PY_LINE).lock

.PHONY: run test test-all test-fast bench bench-peers bench-peers-venv lint typecheck clean-venv fit docs

$(STAMP): $(LOCK) pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet pip==26.3 setuptools==80.9.0
	$(BIN)/python -m pip install --quiet -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

# The main job on the embedded default (the paper's Table 1): the least-squares
# baseline, the Bayesian calibration (resumes if interrupted; a finished run is kept)
# and its report (reports/paper-table1/index.html).
run: $(STAMP)
	$(BIN)/bayes-tactile fit
	$(BIN)/bayes-tactile run runs/paper-table1.toml --if-finished skip
	$(BIN)/bayes-tactile report runs/paper-table1 --out reports/paper-table1

fit: $(STAMP)
	$(BIN)/bayes-tactile fit

# Two workers (pytest-xdist), each test file on one of them (module fixtures built once),
# the files in the order tests/conftest.py gives (those with slow tests first).
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder

# Every supported Python line: the interpreters are found by scripts/find_python.sh
# (PATH, then pyenv); a missing one fails loudly.
test-all:
	$(MAKE) test PYTHON="$$(scripts/find_python.sh 3.11)" VENV=.venv-py3.11
	$(MAKE) test PYTHON="$$(scripts/find_python.sh 3.13)" VENV=.venv-py3.13

# A Python line without a lock: say how to write one.
requirements/py%.lock:
	@echo "no lock file for Python $* ($@); supported: 3.11 and 3.13." >&2
	@echo "write one with: python3 scripts/lock.py <python$*>" >&2
	@false

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder -m "not slow"

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run

# Section l (peers) of the benchmarks (time-to-quality against NumPyro and PyMC) with the
# peers installed: in a venv of its own (.venv-peers: the lock plus the
# `bench` extra, the lock's versions kept), so .venv never gets jax or pymc.
# `make bench` in .venv reports "peer not installed" for that section.
PEERS_VENV := .venv-peers
PEERS_STAMP := $(PEERS_VENV)/.installed

$(PEERS_STAMP): $(LOCK) pyproject.toml
	test -x $(PEERS_VENV)/bin/python || $(PYTHON) -m venv $(PEERS_VENV)
	$(PEERS_VENV)/bin/python -m pip install --quiet pip==26.3 setuptools==80.9.0
	$(PEERS_VENV)/bin/python -m pip install --quiet -r $(LOCK)
	$(PEERS_VENV)/bin/python -m pip install --quiet -c $(LOCK) --no-build-isolation -e ".[bench]"
	touch $(PEERS_STAMP)

bench-peers-venv: $(PEERS_STAMP)

bench-peers: $(PEERS_STAMP)
	$(PEERS_VENV)/bin/python -m benchmarks.run --only peers

lint: $(STAMP)
	$(BIN)/ruff check bayes_tactile tests benchmarks
	$(BIN)/ruff format --check bayes_tactile tests benchmarks

# The package type-checked by mypy ([tool.mypy] in pyproject.toml): no error allowed.
typecheck: $(STAMP)
	$(BIN)/python -m mypy

# The documentation site (docs/_build/html/index.html), offline: warnings are errors
# and every cross-reference must resolve (-n),
# the tutorial scripts run during the build (a failing one fails it), then every
# internal link and anchor of the built HTML is checked without the network.
docs: $(STAMP)
	rm -rf docs/_build/html docs/reference/cli docs/tutorial docs/sg_execution_times.rst
	MPLBACKEND=Agg $(BIN)/sphinx-build -n -W --keep-going -q -b html docs docs/_build/html
	$(BIN)/python docs/check_links.py docs/_build/html

clean-venv:
	rm -rf $(VENV) $(PEERS_VENV)
