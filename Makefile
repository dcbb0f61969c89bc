# crane-hinf: derive, check, generate and run nonlinear H-infinity crane controllers.
#
#   make sim              set up .venv if needed, run the paper's experiments into out/
#   make test             set up .venv if needed, run the test suite (incl. freshness check)
#   make derive           regenerate generated/ from derive/ (commit the result)
#   make check-generated  fail if generated/ is stale
#   make lint             ruff
#   make docs             the reference (docs/ + the API from docstrings) into build/docs;
#                         any warning is an error (mkdocs --strict)
#   make bench            timing benchmark of the control-step paths, the float32 C
#                         step against double, the Dask scaling of a 1000-run sweep
#                         and make sim's wall time; results in out/*.json
#   make readme-check     fail if the README's result tables differ from a fresh make sim run
#   make readme-update    rewrite those README tables from a fresh run
#   make c-lib            static and shared C library in build/ (no Python needed)
#   make c-example        build and run the C closed-loop example (no Python needed)
#   make amalgamation     build/amalgamation/crane_hinf_amalgamated.{c,h} (one file each)
#   make abi-symbols      rewrite csrc/abi/libcranehinf.symbols (commit the diff)
#   make cmake-check      CMake configure, build and install into build/cmake-prefix
#   make firmware-check   install the cross toolchains (apt-get, Debian) if missing, then
#                         check the Cortex-M4/M7 builds, the aarch64 qemu run and the
#                         emulated Cortex-M4/M7 runs and print code size and stack use
#                         (tests/firmware.py)
#   make fmu              FMI 2.0 co-simulation FMUs build/fmu/crane_hinf_controller.fmu
#                         and build/fmu/crane_plant.fmu (uses the venv: fmpy's FMI headers)
#   make fuzz             libFuzzer (clang, ASan + UBSan) over crane_hinf_step and the filter
#                         steps from the committed corpus in fuzz/, FUZZ_SECONDS (default
#                         600) in total; fails on any crash or contract violation
#   make clean            remove build products (keeps .venv)

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export PYTHONHASHSEED := 0

.PHONY: sim test derive check-generated lint docs bench c-lib c-example amalgamation abi-symbols \
	cmake-check fmu firmware-check clean venv readme-check readme-update fuzz

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip 2>&1 | grep -v "^WARNING: Location" || true
	$(PY) -m pip install --quiet -e ".[dev]" 2>&1 | grep -vE "^WARNING: Location|BuildBackendWarning" || true
	$(PY) -c "import crane_ctrl, casadi, scipy, sympy, pytest, xdist"
	touch $(STAMP)

venv: $(STAMP)

sim: $(STAMP)
	$(PY) -m crane_ctrl.sim --out out/sim

# -n auto --dist loadfile: one worker per core, each test file on one worker (its
# module fixtures, e.g. the regeneration of generated/, run once)
test: $(STAMP)
	$(PY) -m pytest -q -n auto --dist loadfile

derive: $(STAMP)
	$(PY) -m derive --out generated

check-generated: $(STAMP)
	$(PY) -m derive.check_generated

lint: $(STAMP)
	$(PY) -m ruff check crane_ctrl derive tests tools

docs: $(STAMP)
	$(PY) -m mkdocs build --strict

bench: $(STAMP)
	$(PY) -m benchmarks.bench --json out/bench.json
	$(PY) -m benchmarks.float32 --json out/float32.json
	$(PY) -m benchmarks.sweep_scaling --json out/sweep_scaling.json
	$(PY) -m benchmarks.sim_time --json out/sim_time.json

readme-check: $(STAMP)
	$(PY) tools/readme_check.py

readme-update: $(STAMP)
	$(PY) tools/readme_check.py --write

# The C targets need only make and a C compiler (never the venv).
FUZZ_SECONDS ?= 600
fuzz:
	$(MAKE) -C fuzz run FUZZ_SECONDS=$(FUZZ_SECONDS)

c-lib:
	$(MAKE) -C csrc lib

c-example:
	$(MAKE) -C csrc example

amalgamation:
	$(MAKE) -C csrc amalgamation

abi-symbols:
	$(MAKE) -C csrc abi-symbols

# Debian packages of the firmware checks (installed only by this target, never by `make test`)
FIRMWARE_PACKAGES := gcc-arm-none-eabi libnewlib-arm-none-eabi gcc-aarch64-linux-gnu \
	libc6-dev-arm64-cross qemu-user qemu-system-arm
SUDO ?= $(shell [ "$$(id -u)" = 0 ] || echo sudo)

firmware-check: $(STAMP)
	@if ! command -v arm-none-eabi-gcc >/dev/null || ! command -v aarch64-linux-gnu-gcc \
	    >/dev/null || ! command -v qemu-aarch64 >/dev/null || ! command -v qemu-system-arm \
	    >/dev/null; then \
	  $(SUDO) apt-get update && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y \
	    --no-install-recommends $(FIRMWARE_PACKAGES); fi
	$(PY) -m pytest -q tests/test_firmware.py
	$(PY) tests/firmware.py

fmu: $(STAMP)
	$(PY) fmu/build_fmu.py --out build/fmu

cmake-check:
	cmake -S . -B build/cmake
	cmake --build build/cmake
	rm -rf build/cmake-prefix
	cmake --install build/cmake --prefix build/cmake-prefix
	build/cmake/one_step

clean:
	rm -rf build out dist *.egg-info .pytest_cache
