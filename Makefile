# One entry point. `make study` sets everything up from nothing (a virtual environment with the
# pinned packages) and runs the whole study on the embedded synthetic data; `make test` runs
# the tests. Both work on a machine with only Python 3.11 and pip.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
PROFILE ?= tiny
ARGS ?=

.PHONY: setup study full realtime reports test benchmark-bvh benchmark-inference benchmark-train clean-build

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

# Re-render, without training, the real reports made from committed results (the sweeps'
# gathered notebooks; 07 keeps its last quiet latency timing; 06 draws its committed runs), then
# the README's headline.
reports: setup
	for sweep in z_target z_dt lstm_size paper_tables planted_feet; do $(PY) -m motion_transition.sweeps --sweep $$sweep --profile full --render-pages || exit 1; done
	$(PY) -m motion_transition.study.variant_pages reports/bandai-namco-2
	$(PY) -m motion_transition.study --profile full --notebooks 00_data,01_manifold,02_sampler,03_evaluation -p restore_release=true -p realtime_latency=false -p timing_repeats=0
	$(PY) -m motion_transition.study --profile heldout --notebooks 01_manifold,02_sampler,03_evaluation -p restore_release=true -p realtime_latency=false -p timing_repeats=0
	$(PY) -m motion_transition.study --profile full --notebooks 06_training_speed -p redraw_committed=true
	$(PY) -m motion_transition.study --profile full --notebooks 04_ablation_z_target,05_ablation_z_dt,07_size_sweep,08_paper_tables,09_planted_feet -p run_sweeps=false -p latency_rounds=0
	$(PY) -m motion_transition.study.refresh

# The real-time default (LSTM 512, the released recipe) trained, released and scored beside the
# reproduction: reports/bandai-namco-2-realtime/.
realtime: setup
	$(PY) -m motion_transition.study --profile realtime $(ARGS)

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
