# Two commands do everything on a fresh machine: `make run` and `make test`.
# The environment (.venv, pinned requirements.txt) is created on first use.
SHELL := /bin/bash
ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
VENV := $(ROOT)/.venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.requirements-installed
SYSTEM_PYTHON ?= python3

.PHONY: setup run test bench clean

setup: $(STAMP)

$(STAMP): $(ROOT)/requirements.txt
	@test -x $(PY) || $(SYSTEM_PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r $(ROOT)/requirements.txt
	@touch $(STAMP)

run: setup
	$(PY) $(ROOT)/scripts/ivhm.py run

test: setup
	cd $(ROOT) && $(PY) -m pytest

bench: setup
	$(PY) $(ROOT)/scripts/ivhm.py bench

clean:
	rm -rf $(ROOT)/runs
