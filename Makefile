# bitelab: `make demo` sets up and runs the main job, `make test` runs the tests.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: setup demo test test-fast lint bench clean

$(BIN)/bitelab: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	$(BIN)/python -m study.trial.precompile
	touch $(BIN)/bitelab

setup: $(BIN)/bitelab

# A small study (data/study_demo.toml) with virtual participants, then its report; re-running
# resumes the study instead of starting over.
demo: setup
	@if [ -f runs/demo/study.toml ]; then $(BIN)/bitelab study resume runs/demo --yes --jobs 2; \
	else $(BIN)/bitelab study run --out runs/demo --protocol data/study_demo.toml --yes --jobs 2; fi
	$(BIN)/bitelab analyze runs/demo --out runs/demo-report

# Everything (what CI runs): the import layers, then every test in parallel on all cores; `test-fast` leaves out the tests marked slow
# (full trials, studies, subprocesses): the inner loop, under a minute.
test: setup
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -q -n auto

test-fast: setup
	$(BIN)/python -m pytest -q -n auto -m "not slow"

# The import layers of pyproject.toml [tool.importlinter] (docs/architecture.md).
lint: setup
	$(BIN)/lint-imports

bench: setup
	$(BIN)/python benchmarks/trial_speed.py --perception ground_truth
	$(BIN)/python benchmarks/trial_speed.py --perception camera

clean:
	rm -rf $(VENV) runs build *.egg-info
