# Quick start: `make run` trains arm_reach; `make test` runs the test suite.
# Both create .venv if missing and install the project into it.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.gps-installed
export MUJOCO_GL ?= egl

.PHONY: run test bench system-deps clean-venv robot-sim robot-sim-venv

$(STAMP): setup.cfg pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# The CPU wheel of torch first: a looser spec can pull a multi-GB CUDA build.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev,ray,deploy]'
	@$(MAKE) --no-print-directory system-deps
	@touch $(STAMP)

# Headless rendering needs Mesa's EGL (or OSMesa); install it where we can.
system-deps:
	@if ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' && ldconfig -p 2>/dev/null | grep -q 'libOSMesa'; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		echo "installing Mesa EGL/OSMesa for headless rendering"; \
		(apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 >/dev/null) \
		|| echo "warning: could not install libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6; image rendering may fail"; \
	else echo "note: for camera images install libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6"; fi

run: $(STAMP)
	$(BIN)/gps run experiments/arm_reach

test: $(STAMP)
	$(BIN)/python -m pytest -q tests

bench: $(STAMP)
	for script in benchmarks/bench_*.py; do echo "== $$script"; $(BIN)/python $$script || exit 1; done

# The robot side for deployment tests and demos: franka-sim (the Franka protocol server) in its own
# environment, .venv-robot-sim, serving the project's Panda on 127.0.0.1 until Ctrl+C.
robot-sim-venv: $(STAMP)
	$(BIN)/python -m agents.franka.robot_sim --create-only

robot-sim: $(STAMP)
	$(BIN)/python -m agents.franka.robot_sim

clean-venv:
	rm -rf $(VENV) .venv-robot-sim
