# Developer entry points. Every target that may start a ROS 2 process keeps DDS on loopback
# (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and uses its own ROS_DOMAIN_ID for the run.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON3 ?= python3

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
ifeq ($(origin ROS_DOMAIN_ID), undefined)
ROS_DOMAIN_ID := $(shell bash -c 'echo $$((20 + RANDOM % 60))')
endif
export ROS_DOMAIN_ID
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export PYTHONUNBUFFERED := 1

.PHONY: venv lint test test-fast demo kinematics-demo study bench docs-tables clean

# The package, its test tools and the build-only rosidl/ament wheels, then crtk_msgs built with
# plain CMake into the venv itself (rcm_control/interfaces/build.py; skipped when up to date).
$(VENV)/.installed: setup.py constraints.txt $(wildcard rcm_control/interfaces/*/*.* rcm_control/interfaces/*/msg/*.msg)
	$(PYTHON3) -m venv $(VENV)
	$(PY) -m pip install -q -U pip
	$(PY) -m pip install -q -c constraints.txt -e '.[test,interfaces]'
	$(PY) -m rcm_control.interfaces.build --build-dir build/interfaces
	touch $@

venv: $(VENV)/.installed

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: lint
	@echo "ROS_AUTOMATIC_DISCOVERY_RANGE=$$ROS_AUTOMATIC_DISCOVERY_RANGE ROS_DOMAIN_ID=$$ROS_DOMAIN_ID"
	$(PY) -m pytest

# The core tests without the ROS and the slow ones (under a minute).
test-fast: venv
	$(PY) -m pytest -m "not ros and not slow" test/core

# The main job: mock PSM, tracker, controller and recorder as separate processes on loopback, a
# simulated thread-grasp trial per controller; report in out/demo/.
demo: venv
	$(PY) -m rcm_control.demo.runner --out out/demo

kinematics-demo: venv
	$(PY) -m rcm_control.examples.lumped_error_demo

# The paper's simulation study (Tables I, II and the figure) into out/study/.
study: venv
	$(PY) -m rcm_control.bench.study --study both --jobs 2 --out out/study

# Kinematics call times and the nodes' tick times, latency and rates.
bench: venv
	$(PY) -m rcm_control.bench.kinematics --json docs/bench/kinematics.json
	$(PY) -m rcm_control.bench.nodes --json docs/bench/nodes.json

# The tables of docs/ regenerated from the committed benchmark JSON.
docs-tables: venv
	$(PY) -m rcm_control.bench.tables

clean:
	rm -rf build install log .pytest_cache .ruff_cache out
