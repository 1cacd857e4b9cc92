# Two commands do everything on a fresh machine: `make run` and `make test`.
# The environment (.venv, pinned requirements.txt, the workspace packages installed
# editable) is created on first use.
SHELL := /bin/bash
ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
VENV := $(ROOT)/.venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.requirements-installed
SYSTEM_PYTHON ?= python3
#: The ROS 2 packages of the workspace: every ros_ws/src/*/setup.py, the one list.
PACKAGES := $(sort $(dir $(wildcard $(ROOT)/ros_ws/src/*/setup.py)))

.PHONY: setup run test test-fast bench docs clean

setup: $(STAMP)

$(STAMP): $(ROOT)/requirements.txt $(ROOT)/ros_ws/src/package_setup.py \
		$(addsuffix setup.py,$(PACKAGES)) $(addsuffix package.xml,$(PACKAGES))
	@test -x $(PY) || $(SYSTEM_PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r $(ROOT)/requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation \
		$(addprefix -e ,$(PACKAGES))
	@touch $(STAMP)

# The command line writes under the working directory: runs/ of the checkout here.
run: setup
	cd $(ROOT) && $(VENV)/bin/ivhm run

test: setup
	cd $(ROOT) && $(PY) -m pytest

test-fast: setup
	cd $(ROOT) && $(PY) -m pytest tests/unit

bench: setup
	cd $(ROOT) && $(VENV)/bin/ivhm bench

docs: setup
	$(PY) $(ROOT)/scripts/make_docs.py

clean:
	rm -rf $(ROOT)/runs
