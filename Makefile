# One entry point. `make study` sets everything up from nothing (a virtual environment with the
# pinned packages) and runs the whole study on the embedded synthetic data; `make test` runs
# the tests. Both work on a machine with only Python 3.11 and pip.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
PROFILE ?= tiny
ARGS ?=

.PHONY: setup study full test benchmark-bvh benchmark-inference benchmark-train clean-build

setup: $(VENV)/.installed

$(VENV)/.installed: requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

study: setup
	$(PY) -m motion_transition.study --profile $(PROFILE) $(ARGS)

full: setup
	$(PY) -m motion_transition.study --profile full $(ARGS)

test: setup
	$(PY) -m pytest -q tests

benchmark-bvh: setup
	$(PY) benchmarks/bench_bvh_read.py $(ARGS)

clean-build:
	rm -rf build

benchmark-inference: setup
	$(PY) benchmarks/bench_inference.py $(ARGS)

benchmark-train: setup
	$(PY) benchmarks/bench_train.py $(ARGS)
