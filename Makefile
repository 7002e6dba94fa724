# spectramesh: every target works alone on a fresh clone (it installs first when .venv is missing).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test lint bench fuzz clean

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

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache
