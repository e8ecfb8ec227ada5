# `make demo` and `make test` are the whole set-up: each creates .venv (Python 3.12) when it is missing,
# installs vibeact with its pinned stack into it, then runs the demo / the whole test suite.
SHELL := /bin/bash
PYTHON ?= $(shell pyenv which python3.12 2>/dev/null || command -v python3.12 || echo python3.12)
VENV := .venv
STAMP := $(VENV)/.installed-stamp
DEMO_OUT ?= outputs/demo
PYTEST_ARGS ?=

.PHONY: demo test lint bench clean

$(VENV)/bin/python:
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 12), sys.version' \
	  || { echo "Python 3.12 is needed (pyenv install 3.12 or set PYTHON=...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(VENV)/bin/python -m pip install -q --upgrade pip
	$(VENV)/bin/python -m pip install -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	HF_HUB_OFFLINE=1 $(VENV)/bin/vibeact demo --out $(DEMO_OUT)

test: $(STAMP)
	HF_HUB_OFFLINE=1 $(VENV)/bin/python -m pytest $(PYTEST_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	for b in io label audio_synth synth_rig estimator envs; do $(VENV)/bin/python benchmarks/$$b.py || exit 1; done

# one deliberate bug at a time in a scratch copy; prints which tests catch each (a few CPU minutes)
.PHONY: mutate
mutate: $(STAMP)
	nice -n 10 $(VENV)/bin/python tests/mutation/run.py

clean:
	rm -rf outputs/demo

# the rerun web viewer in headless Chromium: screenshots under outputs/viewer_check/, fails on an empty view;
# installs Chromium with apt-get where missing (VIEWER_CHECK_ARGS=--no-install: skip instead)
.PHONY: viewer-check
VIEWER_CHECK_ARGS ?=
viewer-check: $(STAMP)
	HF_HUB_OFFLINE=1 $(VENV)/bin/python scripts/viewer_check.py $(VIEWER_CHECK_ARGS)
