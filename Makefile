# Everything runs from a project-local virtual environment, so a fresh machine
# with only python3.11, pip, make and gcc can set up and run with one command.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
WARM   := $(VENV)/.warm

.PHONY: setup run simulate test test-fast bench scene-picture clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# Compile and cache the numba kernels once (again whenever the kernel changes), so no run pays for it.
$(WARM): $(STAMP) tiltrotor_sitl/core/kernel.py
	$(BIN)/tiltrotor-sitl warmup
	touch $(WARM)

setup: $(WARM)

# The main job on embedded defaults.
run: $(WARM)
	$(BIN)/tiltrotor-sitl run

simulate: $(WARM)
	$(BIN)/tiltrotor-sitl simulate --out runs/simulate
	$(BIN)/tiltrotor-sitl figures --out runs/figures

PYTEST_ARGS ?=

test: $(WARM)
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

# The unit tests alone (tests/unit/: in-process, no sockets): under a minute.
test-fast: $(WARM)
	$(BIN)/python -m pytest -q -m unit tests/unit

bench: $(WARM)
	$(BIN)/pip install --quiet -e '.[dev,bench]'
	$(BIN)/python -m pytest -q -s tests/benchmarks -p no:cacheprovider

# The README's picture of the live view's scene, drawn from the entities the view sends (scene.py).
scene-picture: $(WARM)
	$(BIN)/python -m tiltrotor_sitl.telemetry.scene_picture docs/scene.png

clean:
	rm -rf $(VENV) runs
