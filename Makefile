# Laplace — developer commands. `make test` is the one test command (README, .ci/run).
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: test test-fast lint format clean bench

$(VENV)/.installed: requirements-test.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements-test.txt
	touch $@

## test: create .venv (Python 3.11; bpy, cholespy and libigl pinned, numpy and scipy as
## bpy allows), lint, check formatting, run the whole suite
test: $(VENV)/.installed
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m pytest

## test-fast: the inner loop: the suite without the tests marked slow (lint with `make lint`)
test-fast: $(VENV)/.installed
	$(PY) -m pytest -q -m "not slow"

## bench: the benchmark against Blender's Laplacian Deform and libigl (README "Benchmark");
## BENCH_ARGS=--quick for a short run
bench: $(VENV)/.installed
	$(PY) -m bench $(BENCH_ARGS)

lint: $(VENV)/.installed
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: $(VENV)/.installed
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

clean:
	rm -rf $(VENV) dist build wheels out .pytest_cache .ruff_cache

## demo: create .venv like `make test`, deform subdivided Suzanne, write pictures, .obj and .blend to out/demo/
.PHONY: demo
demo: $(VENV)/.installed
	$(PY) -m samples.demo --out out/demo

## build: fetch the wheels the manifest lists into wheels/, validate, write one extension zip
## per platform into dist/ (Blender's own extension CLI, from the bpy wheel or $BLENDER)
.PHONY: build
build: $(VENV)/.installed
	$(PY) scripts/build_extension.py --output-dir dist

## test-matrix: the whole suite on bpy 4.2 LTS (Python 3.11), 5.0.1 (.venv, as `make test`)
## and 5.3 (Python 3.13), each in its own venv with the rest of requirements-test.txt
PYTHON313 ?= $(firstword $(wildcard $(HOME)/.pyenv/versions/3.13*/bin/python3.13) python3.13)
BPY_LTS ?= 4.2.23
BPY_LATEST ?= 5.3.1
.PHONY: test-matrix test-other-bpy
test-matrix: test test-other-bpy

## test-other-bpy: the legs of test-matrix beyond `make test` (.ci/run runs both)
test-other-bpy: .venv-bpy$(BPY_LTS)/.installed .venv-bpy$(BPY_LATEST)/.installed
	.venv-bpy$(BPY_LTS)/bin/python -m pytest
	.venv-bpy$(BPY_LATEST)/bin/python -m pytest

# Blender 4.2 bundles numpy 1.26, so its venv keeps numpy below 2 as well.
.venv-bpy$(BPY_LTS)/.installed: requirements-test.txt
	$(PYTHON) -m venv .venv-bpy$(BPY_LTS)
	grep -vE '^(bpy|numpy)([=<> ]|$$)' requirements-test.txt > .venv-bpy$(BPY_LTS)/requirements.txt
	.venv-bpy$(BPY_LTS)/bin/python -m pip install --quiet --upgrade pip
	.venv-bpy$(BPY_LTS)/bin/python -m pip install --quiet bpy==$(BPY_LTS) "numpy<2" \
		-r .venv-bpy$(BPY_LTS)/requirements.txt
	touch $@

.venv-bpy$(BPY_LATEST)/.installed: requirements-test.txt
	$(PYTHON313) -m venv .venv-bpy$(BPY_LATEST)
	grep -vE '^bpy([=<> ]|$$)' requirements-test.txt > .venv-bpy$(BPY_LATEST)/requirements.txt
	.venv-bpy$(BPY_LATEST)/bin/python -m pip install --quiet --upgrade pip
	.venv-bpy$(BPY_LATEST)/bin/python -m pip install --quiet bpy==$(BPY_LATEST) \
		-r .venv-bpy$(BPY_LATEST)/requirements.txt
	touch $@
