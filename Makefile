# fc_impedance developer entry points (pip/venv workflow, no system ROS needed).
#
#   make venv    create .venv and install requirements + this package (editable)
#   make demo    the main job: the paper (and the Panda) offline, through the ROS graph, recorded; runs/demo
#   make test    pytest, two workers (PYTEST_ARGS="-k foo -x" to pass options, TEST_WORKERS=0 for one process)
#   make lint    ruff check
#   make bench   offline benchmark (bench/bench_offline.py; the others: docs/benchmarks.md)
#   make clean   remove build/test artefacts (keeps .venv; `make distclean` drops it too)
#
# colcon users: `colcon build --packages-select fc_impedance` works as for any
# ament_python package; this Makefile does not need it.

PYTHON ?= python3
VENV   ?= .venv
# The upstream Jazzy ros2 CLI and launch as wheels (not on PyPI), beside the project as in CI; optional.
ROS2_WHEELS ?= ../shared/ros2-wheels
VPY    := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# --- ROS / DDS isolation ------------------------------------------------------
# Everything started from here (tests, demo, bench) talks DDS on loopback only.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PYTHONUNBUFFERED := 1

# One DDS domain per make invocation, so concurrent sessions / CI runs on the
# same host do not see each other's nodes. A non-empty ROS_DOMAIN_ID from the
# environment or the command line (make test ROS_DOMAIN_ID=7) is respected.
# Simply-expanded (:=) so it is drawn once per make run, not once per recipe.
# 1..101 is the range that is valid with the default DDS port mapping on Linux.
ifeq ($(strip $(ROS_DOMAIN_ID)),)
ROS_DOMAIN_ID := $(shell $(PYTHON) -c 'import random; print(random.SystemRandom().randint(1, 101))')
endif
export ROS_DOMAIN_ID

.PHONY: venv demo test lint bench clean distclean

# --- virtualenv ---------------------------------------------------------------
$(VPY):
	$(PYTHON) -m venv $(VENV)

# Re-installs only when requirements or packaging metadata change.
#
# The package is installed editable through pip (PEP 660). pip ignores
# setup.cfg's [develop]/[install] script dirs, which only colcon's
# `setup.py develop|install` honour, so the console scripts (fc-reproduce,
# fc-bringup, fc-report, simulator, ...) land in $(VENV)/bin as usual.
# Editable installs do not install data_files (package.xml, config/*.yaml,
# ament index marker) into $(VENV)/share; code finds config/ via the source tree.
# --no-deps: runtime deps come from requirements.txt, not install_requires.
$(STAMP): requirements.txt setup.py setup.cfg | $(VPY)
	$(VPY) -m pip install --upgrade pip
	$(VPY) -m pip install -r requirements.txt
	$(VPY) -m pip install --no-deps -e .
	@# --no-deps: the wheels name upstream distributions that PyPI spells differently or lacks; their PyPI run-time
	@# deps (packaging, psutil, osrf-pycommon) are pinned in requirements.txt. Tests that need `ros2` skip without them.
	@if ls $(ROS2_WHEELS)/*.whl >/dev/null 2>&1; then \
	  $(VPY) -m pip install --no-deps $(ROS2_WHEELS)/*.whl && test -x $(VENV)/bin/ros2; \
	else echo "make venv: no $(ROS2_WHEELS)/*.whl: the ros2 CLI and launch tests will be skipped"; fi
	@test -x $(VENV)/bin/fc-reproduce || { echo "console scripts missing from $(VENV)/bin" >&2; exit 1; }
	touch $@

venv: $(STAMP)

# --- targets ------------------------------------------------------------------
# The main job: the paper's section 5 through the ROS stack.
#  1. fc-reproduce: the offline runner (the reference), with its figures, every scenario on the builtin engine
#     and again on MuJoCo
#  2. fc-bringup --record: each scenario through the ROS graph (simulator,
#     trajectory, impedance controller, recorder) in lockstep, into a rosbag2 bag
#  3. the Panda scenarios on MuJoCo through the ROS graph (fc-bringup --engine mujoco), recorded too
#  4. fc-report: metrics, figures and report from the bags, beside the offline (and MuJoCo)
#     values (each bag against the offline run of its engine); prints the claims table and the report's path
DEMO      ?= runs/demo
SCENARIOS ?= case1_hogan case1_force_cancel case2_adaptive
ARM_SCENARIOS ?= panda_wall_hogan panda_wall_force_cancel panda_wall_adaptive
demo: venv
	@if [ -e $(DEMO) ]; then echo "make demo: replacing the previous $(DEMO)"; rm -rf $(DEMO); fi
	$(VENV)/bin/fc-reproduce --out $(DEMO)/offline
	$(VENV)/bin/fc-reproduce --engine mujoco --no-figures --out $(DEMO)/offline_mujoco
	@for s in $(SCENARIOS); do \
	  echo "== $$s through the ROS graph, recorded to $(DEMO)/bags/$$s"; \
	  $(VENV)/bin/fc-bringup config/$$s.yaml --record $(DEMO)/bags/$$s --log-level warn || exit 1; \
	done
	@for s in $(ARM_SCENARIOS); do \
	  echo "== $$s (7-joint Panda) on MuJoCo through the ROS graph, recorded to $(DEMO)/bags/$$s"; \
	  $(VENV)/bin/fc-bringup config/$$s.yaml --engine mujoco --record $(DEMO)/bags/$$s --log-level warn || exit 1; \
	done
	$(VENV)/bin/fc-report $(addprefix $(DEMO)/bags/,$(SCENARIOS) $(ARM_SCENARIOS)) --offline $(DEMO)/offline \
	  --mujoco $(DEMO)/offline_mujoco --out $(DEMO)/report

# Two pytest-xdist workers: most tests wait on processes and discovery, so two keep both cores busy. Each worker
# talks on its own ROS domain (the session's + its index, test/conftest.py). TEST_WORKERS=0 runs in this process.
TEST_WORKERS ?= 2
test: venv
	@echo "ROS_DOMAIN_ID=$(ROS_DOMAIN_ID) ROS_AUTOMATIC_DISCOVERY_RANGE=$(ROS_AUTOMATIC_DISCOVERY_RANGE)"
	$(VPY) -m pytest -n $(TEST_WORKERS) --dist loadgroup $(PYTEST_ARGS)

lint: venv
	$(VENV)/bin/ruff check .

bench: venv
	$(VPY) bench/bench_offline.py

clean:
	rm -rf build install log runs .pytest_cache .ruff_cache *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
