# VENV: the virtualenv; LOCK: the pip constraints it is installed with (empty: the newest versions the ranges allow)
VENV ?= .venv
LOCK ?= requirements.lock
PY := $(VENV)/bin/python
AVP := $(VENV)/bin/avp
CONFIG ?= configs/octagon.yaml
WORKERS ?= 2

.PHONY: install test test-all test-latest lock versions lint likelihoods bench table1 test-browser figures zoo experiment-b clean docs

$(VENV)/installed: pyproject.toml $(LOCK)
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(if $(LOCK),-c $(LOCK)) -e '.[dev]'
	touch $@

# The paper's path of the numba kernels (the GMM update, estimates and criterion: what `make table1` calls)
# compiled once into numba's disk cache, again whenever their source changes (every kernel module of
# avp_cli/kernels/, and arrays.py whose constants they compile in; each kernel is stamped with them all). The
# other kernels compile on first use, into the same cache (a run compiles those of its methods before its
# workers start).
$(VENV)/kernels-compiled: $(VENV)/installed $(wildcard avp_cli/kernels/*.py) avp_cli/core/arrays.py
	$(PY) -c "from avp_cli import kernels; kernels.warm_up(('update', 'estimates', 'planner'))"
	touch $@

install: $(VENV)/installed $(VENV)/kernels-compiled

test: $(VENV)/installed $(VENV)/kernels-compiled versions
	$(PY) -m pytest -q

# The versions a test run uses (the libraries of every provenance record, and numba).
versions: $(VENV)/installed
	@$(PY) -c "from importlib.metadata import version; from avp_cli.io.provenance import versions; \
	v = dict(versions(), numba=version('numba'), llvmlite=version('llvmlite')); \
	print('versions:', ', '.join(f'{k} {x}' for k, x in v.items()))"

# The fast suite on the newest versions pyproject.toml's ranges allow (a virtualenv of its own, .venv-latest).
test-latest:
	$(MAKE) test VENV=.venv-latest LOCK=

# requirements.lock anew: the newest versions the ranges allow, resolved in a scratch virtualenv.
lock:
	rm -rf .venv-lock && python3 -m venv .venv-lock
	.venv-lock/bin/python -m pip install --quiet --upgrade pip
	.venv-lock/bin/python -m pip install --quiet -e '.[dev]'
	{ echo "# The exact versions \`make install\` installs (pip constraints), resolved from pyproject.toml's ranges"; \
	  echo "# on $$(date -u +%F) by \`make lock\` (Python $$(.venv-lock/bin/python -c 'import platform; print(platform.python_version())'))."; \
	  echo "# \`make test-latest\` tests the newest versions the ranges allow instead."; \
	  .venv-lock/bin/python -m pip freeze --exclude-editable; } > requirements.lock
	rm -rf .venv-lock

test-all: $(VENV)/installed $(VENV)/kernels-compiled
	$(PY) -m pytest -q -m ''

# ruff (the checks, and the house style: `ruff format`) on everything; mypy on the whole package, every layer ([tool.mypy] in pyproject.toml)
lint: $(VENV)/installed
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

likelihoods: $(VENV)/installed $(VENV)/kernels-compiled
	$(AVP) train-likelihoods $(CONFIG) --if-needed

# The speed targets: per-phase step times on both backends, the Table I protocol's wall time on both, the
# peers at matched accuracy on each backend (compiled vs compiled, then numpy vs numpy; 200 paired trials per
# method; takes minutes), the search over 72 candidates
# against 10 (trains the circle and camera-frame likelihoods if missing), and experiment B's planned step
# (trains and builds its grid if missing: minutes, once).
bench: likelihoods
	$(PY) benchmarks/bench_mixture.py
	$(AVP) bench $(CONFIG)
	$(AVP) bench $(CONFIG) --profile
	$(PY) benchmarks/bench_table1.py --workers $(WORKERS)
	$(AVP) bench $(CONFIG) --compare --workers $(WORKERS) --backend numba
	$(AVP) bench $(CONFIG) --compare --workers $(WORKERS) --backend numpy
	$(AVP) train-likelihoods configs/octagon_circle.yaml --if-needed
	$(AVP) train-likelihoods configs/octagon_camera.yaml --if-needed
	$(PY) benchmarks/bench_search.py
	$(AVP) build $(EXPB_CONFIG)
	$(AVP) bench $(EXPB_CONFIG) --steps 200

# The paper's Table I: 1000 trials × {random, planned} × {17.5°, 27.5°}; resumes an interrupted run. The report's
# tables and figures, and all of them with the likelihood fit figures in one page, results/table1/report.html
# (docs/report.md).
TABLE1_LIKELIHOODS ?= data/likelihoods/$(basename $(notdir $(CONFIG))).npz
table1: likelihoods
	$(AVP) run-trials $(CONFIG) --workers $(WORKERS) --out results/octagon.csv --resume
	$(AVP) report results/octagon.csv --paper --out results/table1 --force --html --likelihoods $(TABLE1_LIKELIHOODS)

# The HTML report in a real browser (not part of `make test`): installs Debian's chromium if it is missing, makes
# a small Table I run with steps and a small sweep, writes their report.html and opens each in headless Chromium
# (and results/table1/report.html if `make table1` wrote it); fails on a console error, a request that leaves
# the file, a figure not drawn or an image not shown. Screenshots of every section in BROWSER_OUT/screenshots.
BROWSER_OUT ?= results/browser
BROWSER_TRIALS ?= 40
test-browser: likelihoods
	@command -v chromium >/dev/null || { if [ "$$(id -u)" = 0 ]; then apt-get update -q && apt-get install -y -q chromium; \
		else sudo apt-get update -q && sudo apt-get install -y -q chromium; fi; }
	$(AVP) run-trials $(CONFIG) --trials $(BROWSER_TRIALS) --workers $(WORKERS) --out $(BROWSER_OUT)/table1/results.csv \
		--steps $(BROWSER_OUT)/table1/steps.csv --force --no-progress
	$(AVP) report $(BROWSER_OUT)/table1/results.csv --steps $(BROWSER_OUT)/table1/steps.csv --paper \
		--out $(BROWSER_OUT)/table1 --force --html > /dev/null
	$(AVP) sweep $(CONFIG) --set planner.revisit_penalty=0,0.5,2 --trials $(BROWSER_TRIALS) --threshold 17.5 \
		--workers $(WORKERS) --out $(BROWSER_OUT)/sweep.csv --force --no-progress > /dev/null
	$(AVP) report $(BROWSER_OUT)/sweep.csv --out $(BROWSER_OUT)/sweep --force --html > /dev/null
	$(PY) tests/browser/check_reports.py --screenshots $(BROWSER_OUT)/screenshots \
		$(BROWSER_OUT)/table1/report.html $(BROWSER_OUT)/sweep/report.html $(wildcard results/table1/report.html)

# Figures 4 and 5 of the paper for one planned trial, plus the distributions of the Table I run if present.
figures: likelihoods
	$(AVP) run-trials $(CONFIG) --trials 1 --strategy planned --threshold 17.5 --workers 1 \
		--out results/figures/trial.csv --steps results/figures/steps.csv --force
	$(AVP) report results/figures/trial.csv --steps results/figures/steps.csv --out results/figures --force

# The zoo: every planner × filter variant on each configs/zoo/*.yaml (trained once, cached), then one table.
# Resumes an interrupted run; ZOO_TRIALS, ZOO_LAMBDA (movement cost, nats/m) and ZOO_LOOKAHEAD (config names
# that also run the two-step lookahead) can be overridden. Prints the wall time, then the diagnosis of the paper's
# planner (docs/planners.md) with its figure.
ZOO_CONFIGS ?= $(wildcard configs/zoo/*.yaml)
ZOO_OUT ?= results/zoo
ZOO_TRIALS ?= 300
ZOO_LAMBDA ?= 0.05
ZOO_LOOKAHEAD ?= zoo_octagon
zoo: $(VENV)/installed $(VENV)/kernels-compiled
	$(AVP) zoo run $(ZOO_CONFIGS) --out $(ZOO_OUT) --trials $(ZOO_TRIALS) --movement-cost $(ZOO_LAMBDA) \
		--workers $(WORKERS) $(foreach c,$(ZOO_LOOKAHEAD),--lookahead $(c)) --no-progress
	@mkdir -p $(ZOO_OUT)/table
	$(AVP) zoo table $(ZOO_OUT)/*.csv --csv $(ZOO_OUT)/table/zoo.csv | tee $(ZOO_OUT)/table/zoo.md
	$(AVP) zoo diagnose $(ZOO_CONFIGS) --table $(ZOO_OUT)/table/zoo.csv --save $(ZOO_OUT)/table/diagnosis.npz \
		--figure $(ZOO_OUT)/table/diagnosis.png | tee $(ZOO_OUT)/table/diagnosis.md

# The paper's experiment B: real SIFT features of rendered tins. Trains (renders) and builds the detection grid
# only if missing or stale (both cached under data/), then planned vs random over EXPB_TRIALS paired trials on
# the 10-viewpoint ring (resumes an interrupted run), Table I and the figures (6, 7, views.png, errors.png).
EXPB_CONFIG ?= configs/jam_tin.yaml
EXPB_OUT ?= results/experiment_b
EXPB_TRIALS ?= 1000
experiment-b: $(VENV)/installed $(VENV)/kernels-compiled
	$(AVP) build $(EXPB_CONFIG) --figures $(EXPB_OUT)
	@start=$$(date +%s); $(AVP) run-trials $(EXPB_CONFIG) --trials $(EXPB_TRIALS) --workers $(WORKERS) \
		--out $(EXPB_OUT)/jam_tin.csv --resume && echo "experiment-b trials: $$(( $$(date +%s) - start )) s wall" >&2
	$(AVP) report $(EXPB_OUT)/jam_tin.csv --out $(EXPB_OUT) --force

clean:
	rm -rf .venv .venv-latest results .pytest_cache .mypy_cache

# docs/config.md, the config reference generated from the schemas (tests/docs/test_config_reference.py fails when it is stale)
docs: $(VENV)/installed
	$(AVP) config-reference > docs/config.md.tmp && mv docs/config.md.tmp docs/config.md
