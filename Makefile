# spectramesh: every target works alone on a fresh clone (it installs first when .venv is missing).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test lint bench fuzz native native-asan clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m spectramesh.cli.demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

FUZZ_SECONDS ?= 600
fuzz: $(STAMP)
	$(BIN)/python -m spectramesh.fuzz --seconds $(FUZZ_SECONDS) --corpus tests/fuzz/corpus --crashes tests/fuzz/crashes

# The native decoder (native/, issue 21; in progress): CMake, a C++17 compiler and
# Debian's libgtest-dev. `make native` builds native/build (Release); `make native-asan`
# builds native/build-asan with AddressSanitizer + UndefinedBehaviorSanitizer and runs
# the GoogleTests and the conformance tests (tests/test_native.py) on it.
NATIVE_JOBS ?= 2
native:
	cmake -S native -B native/build -DCMAKE_BUILD_TYPE=Release
	cmake --build native/build -j $(NATIVE_JOBS)

native-asan: $(STAMP)
	cmake -S native -B native/build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSMSH_SANITIZE=ON
	cmake --build native/build-asan -j $(NATIVE_JOBS)
	native/build-asan/smsh_tests
	SMSH_DECODE=native/build-asan/smsh-decode $(BIN)/python -m pytest -q tests/test_native.py tests/test_native_connectivity.py

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache native/build native/build-asan
