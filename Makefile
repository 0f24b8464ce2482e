# The Bricard hand: two commands for users (`make demo`, `make test`), a few for developers.
# Every target creates the project's own virtual environment (.venv) from nothing when needed.

SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV    ?= .venv
PY      := $(VENV)/bin/python
# Jazzy's own Python is 3.12; use it when it really runs (a pyenv shim may exist and fail).
PYTHON  ?= $(shell for p in python3.12 python3; do $$p -c '' >/dev/null 2>&1 && { echo $$p; break; }; done)
STAMP   := $(VENV)/.installed
PKGS    := src/bricard_hand_msgs_py src/bricard_hand_kinematics src/bricard_hand_driver
OUT     ?= out
ARDUINO_MK := /usr/share/arduino/Arduino.mk

.PHONY: help setup firmware-deps sim-deps firmware lint colcon control-msgs test test-quick demo trace analysis description bench clean

help:
	@echo "make demo   - run the Bricard hand demo on the simulated hand"
	@echo "make test   - set up from nothing, build (colcon + firmware), lint and run every test"
	@echo "make analysis OUT=dir - paper figures and Table II report"
	@echo "make description - the hand's URDF in OUT/ and its picture in docs/img/"
	@echo "make bench  - run every benchmark in bench/, write the figures to docs/benchmarks.md"
	@echo "make trace OBJECT=orange PALM_MODE=half - one MuJoCo trial traced, OUT/trace/*.png"

$(STAMP): requirements.txt requirements-dev.txt requirements-sim.txt $(foreach p,$(PKGS),$(p)/setup.py)
	@test -n "$(PYTHON)" || { echo "no working python3 found"; exit 1; }
	@echo "== creating $(VENV) with $(PYTHON) ($$($(PYTHON) --version))"
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements-dev.txt
	$(PY) -m pip install --quiet --no-deps $(foreach p,$(PKGS),-e $(p))
	@touch $@

setup: $(STAMP) firmware-deps sim-deps

# Debian's Arduino toolchain builds the Nano sketch and simavr runs the same .elf in tests;
# installed here so a clean machine works.
APT_PKGS    := arduino-mk arduino-core-avr simavr libsimavr-dev libelf-dev
SIMAVR_H    := /usr/include/simavr/sim_avr.h
firmware-deps:
	@if [ ! -f $(ARDUINO_MK) ] || [ ! -f $(SIMAVR_H) ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "== installing $(APT_PKGS) (apt)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(APT_PKGS) >/dev/null; \
	  else \
	    echo "firmware tools missing: run 'sudo apt-get install $(APT_PKGS)'"; exit 1; \
	  fi; \
	fi

# The MuJoCo world renders its pictures offscreen through Mesa's EGL (MUJOCO_GL=egl): no
# display, no GPU.  Installed here so a clean machine works, as the firmware tools are.
SIM_APT_PKGS := libegl1 libegl-mesa0 libgl1-mesa-dri libgl1
EGL_LIB      := /usr/lib/x86_64-linux-gnu/libEGL_mesa.so.0
sim-deps:
	@if [ ! -e $(EGL_LIB) ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "== installing $(SIM_APT_PKGS) (apt)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(SIM_APT_PKGS) >/dev/null; \
	  else \
	    echo "offscreen rendering libraries missing: run 'sudo apt-get install $(SIM_APT_PKGS)'"; exit 1; \
	  fi; \
	fi

firmware: firmware-deps
	$(MAKE) -C firmware/bricard_fingertips

lint: $(STAMP)
	$(VENV)/bin/ruff check src test bench tools

colcon: $(STAMP)
	$(PY) tools/check_workspace.py

# control_msgs (the types of the gripper_cmd action) has no wheel.  Where ../shared/ros is
# there, its script builds it from the ROS 2 wheels into the user's cache directory (2-3 min
# the first time, nothing afterwards) and the tests run with its setup file sourced, so the node
# processes they start see it too.  Without it the hand runs without the action and the action
# tests skip, saying why.
CONTROL_MSGS_BUILD := ../shared/ros/build-control-msgs
CONTROL_MSGS       ?= $(or $(XDG_CACHE_HOME),$(HOME)/.cache)/bricard-hand/control_msgs
WITH_CONTROL_MSGS   = if [ -x $(CONTROL_MSGS_BUILD) ]; then \
	  $(CONTROL_MSGS_BUILD) "$(CONTROL_MSGS)" "$(abspath $(PY))" && . "$(CONTROL_MSGS)/install/setup.sh"; \
	else echo "== $(CONTROL_MSGS_BUILD) not found: no control_msgs, the gripper_cmd tests skip"; fi
control-msgs: $(STAMP)
	@$(WITH_CONTROL_MSGS)

test: setup lint colcon
	@$(WITH_CONTROL_MSGS) && $(PY) -m pytest test

test-quick: $(STAMP)
	@$(WITH_CONTROL_MSGS) && $(PY) -m pytest test -x -q

analysis: $(STAMP)
	$(VENV)/bin/palm_analysis --out $(OUT)/analysis

# The URDF the driver publishes with config/hand.yaml, and the README's picture of it (drawn
# from the URDF's own forward kinematics).
description: $(STAMP)
	@mkdir -p $(OUT)
	$(VENV)/bin/hand_description config/hand.yaml -o $(OUT)/bricard_hand.urdf \
	  --picture docs/img/hand_description.png

# The demo: the whole hand on the simulator.  OBJECT, PALM_MODE and HOLD choose the scenario;
# DEMO_ARGS passes anything else (e.g. DEMO_ARGS="--record run.csv").
# PHYSICS=mujoco runs it in the MuJoCo world (the paper's lift-hold-move, out/demo/hand.png).
OBJECT    ?= apple
PALM_MODE ?= auto
HOLD      ?= 3
PHYSICS   ?= planar
demo: setup colcon
	. install/setup.sh && install/bricard_hand_driver/lib/bricard_hand_driver/demo \
	  --object $(OBJECT) --palm-mode $(PALM_MODE) --hold $(HOLD) --physics $(PHYSICS) \
	  --out $(OUT)/demo $(DEMO_ARGS)

# One lockstep trial in the MuJoCo world, traced against simulated time (forces, push angles,
# joints, the object's place): OUT/trace/OBJECT_MODE.png; TRACE_ARGS e.g. "--csv t.csv".
trace: setup
	$(PY) -m bricard_hand_driver.sim.trial_trace $(OBJECT) --palm-mode $(PALM_MODE) \
	  --out $(OUT)/trace/$(OBJECT)_$(PALM_MODE).png $(TRACE_ARGS)

# Every bench in bench/ (names starting with _ are helpers), one after the other; the figures
# go to docs/benchmarks.md with the machine and the load.  BENCH_ARGS passes options to
# tools/bench_report.py, e.g. BENCH_ARGS="--only latency,grasp --out /tmp/b.md".
bench: setup colcon
	$(PY) tools/bench_report.py $(BENCH_ARGS)

clean:
	rm -rf build install log $(OUT) .pytest_cache
