# dmsmd_ros — everything from a fresh clone: `make demo` (default simulation) and `make test`.
# Needs Python 3.11 (the ROS 2 Jazzy wheels are cp311); no system ROS.

SHELL := /bin/bash
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV := .venv
STAMP := $(VENV)/.installed
SOURCES := $(shell find dmsmd_ros msg_schemas scenarios resource -type f -not -name '*.pyc') package.xml setup.py setup.cfg
BUILT := install/dmsmd_ros/share/dmsmd_ros/package.xml
# keep DDS on this host (README, "Several hosts" for the other case)
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
# the wheels' packages live in the venv, which install/setup.bash leaves off AMENT_PREFIX_PATH (README)
ENV := source $(VENV)/bin/activate && source install/setup.bash && export AMENT_PREFIX_PATH="$$AMENT_PREFIX_PATH:$$VIRTUAL_ENV"
RUN := install/dmsmd_ros/lib/dmsmd_ros

.PHONY: venv build demo test test-core lint bench clean

venv: $(STAMP)
$(STAMP): requirements/wheels.txt
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else "Python 3.11 is needed (the ROS 2 Jazzy wheels are cp311); set PYTHON=/path/to/python3.11")'
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r requirements/wheels.txt
	touch $@

build: $(BUILT)
$(BUILT): $(STAMP) $(SOURCES)
	source $(VENV)/bin/activate && colcon --log-base log build --base-paths . --build-base build --install-base install
	touch $@

# the main job: the default simulation (the paper's 8-agent ring), recorded to $(DEMO_OUT)/demo.mcap, and its
# report in $(DEMO_OUT)/demo_report/ (the old one removed first); DEMO_ARGS add to simulate's arguments
# (make demo DEMO_ARGS="--agents 50 --graph geometric --steps 200")
DEMO_OUT ?= runs
DEMO_ARGS ?=
demo: build
	rm -rf $(DEMO_OUT)/demo.mcap $(DEMO_OUT)/demo_report
	$(ENV) && $(RUN)/simulate --record $(DEMO_OUT)/demo.mcap $(DEMO_ARGS)
	$(ENV) && $(RUN)/report $(DEMO_OUT)/demo.mcap --out $(DEMO_OUT)/demo_report

# regenerate every table and figure under benchmarks/ (long: see benchmarks/README.md)
bench: build
	$(ENV) && scripts/bench all

test: build
	$(ENV) && python -m pytest -q test $(PYTEST_ARGS)

# the fast tier: every test that needs neither ROS nor the build (numerical core, mapping, datasets, report
# readers, benchmarks on tiny cases), from the source tree; its time: benchmarks/README.md
test-core: $(STAMP)
	source $(VENV)/bin/activate && PYTHONPATH=. python -m pytest -q -m "not ros and not slow" test $(PYTEST_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check dmsmd_ros test scripts

clean:
	rm -rf build install log .pytest_cache
