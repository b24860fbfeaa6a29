# Everything runs from a project-local virtual environment, so a fresh machine
# with only python3.11, pip, make and gcc can set up and run with one command.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup run simulate figures test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	# Compile and cache the numba kernels once, so no later run pays for it.
	$(BIN)/tiltrotor-sitl warmup
	touch $(STAMP)

setup: $(STAMP)

# The main job on embedded defaults.
run: $(STAMP)
	$(BIN)/tiltrotor-sitl run

simulate: $(STAMP)
	$(BIN)/tiltrotor-sitl simulate --out runs/simulate
	$(BIN)/tiltrotor-sitl figures --out runs/figures

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/pip install --quiet -e '.[dev,bench]'
	$(BIN)/python -m pytest -q -s tests/benchmarks -p no:cacheprovider

clean:
	rm -rf $(VENV) runs
