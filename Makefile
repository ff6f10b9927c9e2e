PY := .venv/bin/python
AVP := .venv/bin/avp
CONFIG ?= configs/octagon.yaml

.PHONY: install test test-all lint bench table1 figures clean

.venv/installed: pyproject.toml
	python3 -m venv .venv
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $@

install: .venv/installed

test: .venv/installed
	$(PY) -m pytest -q

test-all: .venv/installed
	$(PY) -m pytest -q -m ''

lint: .venv/installed
	.venv/bin/ruff check .

bench: .venv/installed
	$(PY) benchmarks/bench_mixture.py

clean:
	rm -rf .venv results .pytest_cache
