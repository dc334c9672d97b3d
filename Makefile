# fc_impedance developer entry points (pip/venv workflow, no system ROS needed).
#
#   make venv    create .venv and install requirements + this package (editable)
#   make demo    offline reproduction run into runs/reproduce
#   make test    pytest (PYTEST_ARGS="-k foo -x" to pass options)
#   make lint    ruff check
#   make bench   offline benchmark
#   make clean   remove build/test artefacts (keeps .venv; `make distclean` drops it too)
#
# colcon users: `colcon build --packages-select fc_impedance` works as for any
# ament_python package; this Makefile does not need it.

PYTHON ?= python3
VENV   ?= .venv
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
	@test -x $(VENV)/bin/fc-reproduce || { echo "console scripts missing from $(VENV)/bin" >&2; exit 1; }
	touch $@

venv: $(STAMP)

# --- targets ------------------------------------------------------------------
# For now the demo is the offline reproduction; it becomes the ROS bring-up
# (fc-bringup: simulator + controller + trajectory + recorder) later.
demo: venv
	$(VENV)/bin/fc-reproduce --out runs/reproduce

test: venv
	@echo "ROS_DOMAIN_ID=$(ROS_DOMAIN_ID) ROS_AUTOMATIC_DISCOVERY_RANGE=$(ROS_AUTOMATIC_DISCOVERY_RANGE)"
	$(VPY) -m pytest $(PYTEST_ARGS)

lint: venv
	$(VENV)/bin/ruff check .

bench: venv
	$(VPY) bench/bench_offline.py

clean:
	rm -rf build install log runs .pytest_cache .ruff_cache *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
