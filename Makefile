PY := .venv/bin/python
AVP := .venv/bin/avp
CONFIG ?= configs/octagon.yaml
WORKERS ?= 2

.PHONY: install test test-all lint likelihoods bench table1 figures clean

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

likelihoods: .venv/installed
	$(AVP) train-likelihoods $(CONFIG) --if-needed

bench: likelihoods
	$(PY) benchmarks/bench_mixture.py
	$(AVP) bench $(CONFIG)

# The paper's Table I: 1000 trials × {random, planned} × {17.5°, 27.5°}; resumes an interrupted run.
table1: likelihoods
	$(AVP) run-trials $(CONFIG) --workers $(WORKERS) --out results/octagon.csv --resume
	$(AVP) report results/octagon.csv --paper --out results/table1 --force

# Figures 4 and 5 of the paper for one planned trial, plus the distributions of the Table I run if present.
figures: likelihoods
	$(AVP) run-trials $(CONFIG) --trials 1 --strategy planned --threshold 17.5 --workers 1 \
		--out results/figures/trial.csv --steps results/figures/steps.csv --force
	$(AVP) report results/figures/trial.csv --steps results/figures/steps.csv --out results/figures --force

clean:
	rm -rf .venv results .pytest_cache
