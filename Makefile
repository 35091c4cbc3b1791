# Two commands do all the set-up: `make run` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON ?= python3
export RAY_USAGE_STATS_ENABLED := 0

.PHONY: install run test test-fast lint bench bench-peers clean

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -U pip
	$(PY) -m pip install -q -e '.[test,minari]'
	touch $@

install: $(VENV)/.installed

run: install
	$(PY) launch.py --workers 2

# Two pytest workers: every Ray test runs on one of them, in turn (tests/conftest.py), the rest on the other.
PYTEST := $(PY) -m pytest -x -q -n 2 --dist loadgroup --durations=15

test: install
	$(PYTEST)

test-fast: install
	$(PYTEST) -m "not slow and not ray"

lint: install
	$(PY) -m ruff check .

bench: install
	$(PY) -m bench.throughput

# Peers at equal PPO settings: SB3 beside our venv (the `bench` extra); RLlib pins gymnasium 1.2.2,
# so it gets a venv of its own.
RLLIB_VENV ?= .venv-rllib
$(RLLIB_VENV)/.installed:
	test -x $(RLLIB_VENV)/bin/python || $(PYTHON) -m venv $(RLLIB_VENV)
	$(RLLIB_VENV)/bin/pip install -q -U pip
	$(RLLIB_VENV)/bin/pip install -q torch==2.13.0 "ray[rllib]==2.61.*" "gymnasium[mujoco]"
	touch $@

bench-peers: install $(RLLIB_VENV)/.installed
	$(PY) -m pip install -q -e '.[test,bench]'
	$(PY) -m bench.peers

clean:
	rm -rf runs .pytest_cache .hypothesis
