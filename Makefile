# rtdsst: two commands do all the setup on a fresh machine (Python >= 3.11, a C++17 compiler).
#   make run    the main job: rtdsst-up on the built-in default case (the paper's system)
#   make test   the whole test suite: the C++ tests (ctest) and pytest
#   make check  the quick tier for the edit-test loop: byte-compile, then pytest without the slow
#               and browser tests (make test and CI still run those)
# Both create the local virtual environment .venv on first use and install the package
# in editable mode: the Python sources are used where they are; the C++ extension is built
# at install, and any make target reinstalls it after a change under cpp/.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.rtdsst-installed
BROWSER_STAMP := $(VENV)/.rtdsst-browser
# Build requirements, installed in the venv because the editable install builds without isolation.
BUILD_DEPS := "scikit-build-core>=0.10" "pybind11>=2.12" "cmeel-eigen>=3.4" ninja cmake
PYTEST_ARGS ?=
# pytest-xdist workers for make test and make check (0: one process). conftest.py keeps each test file on one
# worker and every realtime test on the same worker, one after another; make test runs those on their own.
PYTEST_WORKERS ?= 2
XDIST := -n $(PYTEST_WORKERS) --dist loadgroup
# pytest keeps each test file's assertion-rewritten bytecode in tests/__pycache__ unless PYTHONDONTWRITEBYTECODE
# is set (some shells set it): without that cache every worker rewrites all the test files at each run (~8 s).
PYTEST_PY := PYTHONDONTWRITEBYTECODE= $(PY)

.PHONY: run test check ctest pytest install browser clean

install: $(STAMP)

# No rebuild check at import (scikit-build-core's editable.rebuild costs ~1 s of CPU in every Python
# process that imports the kernel, every node of every run): a change to the C++ sources reinstalls instead.
CPP_SOURCES := $(shell find cpp -type f -not -name '*.md')

$(STAMP): pyproject.toml CMakeLists.txt $(CPP_SOURCES)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(BUILD_DEPS)
	$(PY) -m pip install --quiet --no-build-isolation -e ".[test]"
	touch $(STAMP)

# The browser the report test renders report.html in (PySide6-WebEngine from PyPI, ~700 MB):
# only for the tests, so make run does not wait for it.
browser: $(BROWSER_STAMP)

$(BROWSER_STAMP): $(STAMP)
	$(PY) -m pip install --quiet --no-build-isolation -e ".[test,browser]"
	touch $(BROWSER_STAMP)

run: $(STAMP)
	$(VENV)/bin/rtdsst-up

test: ctest pytest

ctest: $(STAMP)
	$(VENV)/bin/cmake -S . -B build/ctest -G Ninja -DCMAKE_MAKE_PROGRAM=$(abspath $(VENV))/bin/ninja \
		-DCMAKE_BUILD_TYPE=Release -DRTDSST_BUILD_TESTS=ON -DRTDSST_BUILD_PYTHON=OFF -DPython_EXECUTABLE=$(abspath $(PY))
	$(VENV)/bin/cmake --build build/ctest
	$(VENV)/bin/ctest --test-dir build/ctest --output-on-failure

# The tests build their models into the checkout (build/model-cache), never reuse a user's cache:
# a fresh machine and CI see exactly what the code builds.
# RTDSST_BROWSER_TEST=required: the browser test fails, rather than skips, if the browser is missing.
# Two passes: the tests that keep no wall clock on the workers, then the realtime ones (rtdsst-up runs, a
# controller) in one process with the machine to themselves; both always run, either failing fails.
# (Exit code 5: no test of that kind among the PYTEST_ARGS selection.)
pytest: $(STAMP) $(BROWSER_STAMP)
	@export RTDSST_CACHE_DIR=$(abspath build/model-cache) RTDSST_BROWSER_TEST=required; \
	$(PYTEST_PY) -m pytest $(XDIST) -m "not realtime" $(PYTEST_ARGS); a=$$?; \
	$(PYTEST_PY) -m pytest -p no:xdist -m realtime $(PYTEST_ARGS); b=$$?; \
	[ $$a -eq 5 ] && a=0; [ $$b -eq 5 ] && b=0; test $$a -eq 0 && test $$b -eq 0

# The quick tier: a syntax error anywhere (package, tests, benchmarks) fails in seconds, then the tests
# not marked slow or browser, on the same model cache as make test. No browser install needed.
check: $(STAMP)
	$(PY) -m compileall -q python tests bench examples
	RTDSST_CACHE_DIR=$(abspath build/model-cache) $(PYTEST_PY) -m pytest $(XDIST) -W error -m "not slow and not browser" $(PYTEST_ARGS)

clean:
	rm -rf build $(VENV)
