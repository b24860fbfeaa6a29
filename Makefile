# Everything runs from a project-local virtual environment, so a fresh machine
# with only python3.11, pip, make and gcc can set up and run with one command.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
WARM   := $(VENV)/.warm
CKERNEL := $(VENV)/.ckernel

.PHONY: setup run simulate test test-fast bench scene-picture clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The C kernel (setup.py): pip builds it at install; rebuilt in place, offline, whenever its source
# or the layout it is generated from changes (docs/architecture.md "The compiled core, twice").
$(CKERNEL): $(STAMP) setup.py tiltrotor_sitl/core/_ckernel.c tiltrotor_sitl/core/layout.py
	$(BIN)/python setup.py -q build_ext --inplace
	touch $(CKERNEL)

# Compile and cache the numba kernels once (again whenever the kernel or its layout changes), so
# no run pays for it (the numba kernel is the fallback: TILTROTOR_KERNEL=numba, README).
$(WARM): $(CKERNEL) tiltrotor_sitl/core/kernel.py tiltrotor_sitl/core/layout.py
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
