# Two commands do all the set-up: `make run` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON ?= python3
export RAY_USAGE_STATS_ENABLED := 0

.PHONY: install run test test-fast bench bench-peers clean

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -U pip
	$(PY) -m pip install -q -e '.[test]'
	touch $@

install: $(VENV)/.installed

run: install
	$(PY) launch.py --workers 2

test: install
	$(PY) -m pytest -x -q

test-fast: install
	$(PY) -m pytest -x -q -m "not slow"

bench: install
	$(PY) -m distirl.bench.throughput

clean:
	rm -rf runs .pytest_cache .hypothesis
