# spectramesh: every target works alone on a fresh clone (it installs first when .venv is missing).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test lint bench fuzz native native-asan native-fuzz web clean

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
# the GoogleTests and the conformance tests (tests/test_native*.py) on it.
NATIVE_JOBS ?= 2
native:
	cmake -S native -B native/build -DCMAKE_BUILD_TYPE=Release
	cmake --build native/build -j $(NATIVE_JOBS)

native-asan: $(STAMP)
	cmake -S native -B native/build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSMSH_SANITIZE=ON
	cmake --build native/build-asan -j $(NATIVE_JOBS)
	native/build-asan/smsh_tests
# every conformance file (tests/test_native*.py), smsh-decode and the ctypes library of
# this build (beside SMSH_DECODE): the sanitizer runtime preloaded into Python (libstdc++
# too: libasan alone aborts at the first C++ throw), no leak check (Python leaks by design)
	SMSH_DECODE=native/build-asan/smsh-decode \
	  LD_PRELOAD="$$(gcc -print-file-name=libasan.so) $$(gcc -print-file-name=libstdc++.so)" \
	  ASAN_OPTIONS=detect_leaks=0 $(BIN)/python -m pytest -q tests/test_native*.py

# n-fuzz: the libFuzzer target (native/fuzz/fuzz_smsh.cpp; clang, ASan + UBSan) in
# native/build-fuzz: replays native/fuzz/crashes, then fuzzes from the seeds (native/fuzz/
# seeds, tests/fuzz/corpus, the .smsh of tests/fuzz/crashes and tests/fixtures) into
# native/build-fuzz/corpus for FUZZ_SECONDS (0: no limit) or FUZZ_RUNS (-1: no limit);
# a crash is written to native/build-fuzz/crash-* and fails the target.
FUZZ_SECONDS ?= 60
FUZZ_RUNS ?= -1
FUZZ_MAX_LEN ?= 8192
FUZZ_FLAGS ?=
native-fuzz:
	cmake -S native -B native/build-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo \
	  -DCMAKE_CXX_COMPILER=clang++ -DSMSH_FUZZ=ON -DSMSH_TESTS=OFF
	cmake --build native/build-fuzz -j $(NATIVE_JOBS) --target smsh_fuzz
	! ls native/fuzz/crashes/* >/dev/null 2>&1 || native/build-fuzz/smsh_fuzz native/fuzz/crashes/*
	rm -rf native/build-fuzz/seeds && mkdir -p native/build-fuzz/seeds native/build-fuzz/corpus
	cp tests/fuzz/crashes/*.smsh tests/fixtures/*.smsh native/build-fuzz/seeds/
	native/build-fuzz/smsh_fuzz -max_len=$(FUZZ_MAX_LEN) -max_total_time=$(FUZZ_SECONDS) \
	  -runs=$(FUZZ_RUNS) -timeout=10 -rss_limit_mb=2048 -dict=native/fuzz/smsh.dict \
	  -print_final_stats=1 -artifact_prefix=native/build-fuzz/ $(FUZZ_FLAGS) \
	  native/build-fuzz/corpus native/fuzz/seeds tests/fuzz/corpus native/build-fuzz/seeds

# The web (issue 22): libsmsh compiled to WebAssembly with Debian's emscripten (apt-get
# install emscripten node-acorn; its optimiser needs NODE_PATH to find acorn), into
# native/build-wasm, then copied to web/dist/ (smsh.mjs, an ES module, + smsh.wasm).
web:
	NODE_PATH=/usr/share/nodejs emcmake cmake -S native -B native/build-wasm -DCMAKE_BUILD_TYPE=Release
	NODE_PATH=/usr/share/nodejs cmake --build native/build-wasm -j $(NATIVE_JOBS)
	mkdir -p web/dist
	cp native/build-wasm/smsh.mjs native/build-wasm/smsh.wasm web/dist/
	mkdir -p src/spectramesh/htmlreport/assets/wasm  # the report inlines the decoder
	cp web/dist/smsh.mjs web/dist/smsh.wasm src/spectramesh/htmlreport/assets/wasm/

# The web package's tests (web/, issue 22): the conformance corpus written from the Python
# decoder's output (web/build/corpus, remade when its inputs change), then node's test
# runner on web/test/*.test.js (the WASM build of `make web` first, when web/dist has none).
.PHONY: web-test
WEB_CORPUS_INPUTS := web/tools/make_corpus.py tests/golden/cases.py tests/test_malformed.py \
  $(wildcard tests/fixtures/*.smsh tests/fuzz/*/*.smsh) $(shell find src -name '*.py')
web/build/corpus/manifest.json: $(WEB_CORPUS_INPUTS) | $(STAMP)
	PYTHONPATH=$(CURDIR)/src $(BIN)/python web/tools/make_corpus.py
web/dist/smsh.wasm:
	$(MAKE) web
web-test: web/dist/smsh.wasm web/build/corpus/manifest.json
	node --test --test-timeout=600000 web/test/*.test.js

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache native/build native/build-asan native/build-fuzz native/build-wasm web/dist src/spectramesh/htmlreport/assets/wasm
	rm -rf web/build
