# crane-hinf: derive, check, generate and run nonlinear H-infinity crane controllers.
#
#   make sim              set up .venv if needed, run the paper's experiments into out/
#   make test             set up .venv if needed, run the test suite (incl. freshness check)
#   make derive           regenerate generated/ from derive/ (commit the result)
#   make check-generated  fail if generated/ is stale
#   make lint             ruff
#   make bench            timing benchmark of the control-step paths
#   make readme-check     fail if the README's result tables differ from a fresh make sim run
#   make readme-update    rewrite those README tables from a fresh run
#   make c-lib            static and shared C library in build/
#   make c-example        build and run the C closed-loop example
#   make clean            remove build products (keeps .venv)

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export PYTHONHASHSEED := 0

.PHONY: sim test derive check-generated lint bench c-lib c-example clean venv readme-check \
	readme-update

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip 2>&1 | grep -v "^WARNING: Location" || true
	$(PY) -m pip install --quiet -e ".[dev]" 2>&1 | grep -vE "^WARNING: Location|BuildBackendWarning" || true
	$(PY) -c "import crane_ctrl, casadi, scipy, sympy, pytest"
	touch $(STAMP)

venv: $(STAMP)

sim: $(STAMP)
	$(PY) -m crane_ctrl.sim --out out

test: $(STAMP)
	$(PY) -m pytest -q

derive: $(STAMP)
	$(PY) -m derive --out generated

check-generated: $(STAMP)
	$(PY) -m derive.check_generated

lint: $(STAMP)
	$(PY) -m ruff check crane_ctrl derive tests tools

bench: $(STAMP)
	$(PY) -m benchmarks.bench --json out/bench.json

readme-check: $(STAMP)
	$(PY) tools/readme_check.py

readme-update: $(STAMP)
	$(PY) tools/readme_check.py --write

c-lib: $(STAMP)
	$(MAKE) -C csrc lib

c-example: $(STAMP)
	$(MAKE) -C csrc example

clean:
	rm -rf build out dist *.egg-info .pytest_cache
