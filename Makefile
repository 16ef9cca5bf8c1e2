# Two commands do all set-up on a fresh machine (see README):
#   make reproduce   regenerate every figure and table at the default preset
#   make test        run the test suite (notebooks included, at the smoke preset)
#   make site        build the static site of the committed outputs -> _build/site/index.html
# Both create .venv from environment.lock when it is missing or out of date.

SHELL := /bin/bash
PYTHON312 ?= $(shell command -v python3.12 2>/dev/null || ls -1d $(HOME)/.pyenv/versions/3.12.*/bin/python3.12 2>/dev/null | tail -n 1)
UV_VERSION := 0.13.14
TOOLS := .tools
UV := $(TOOLS)/bin/uv
VENV := .venv
STAMP := $(VENV)/.thesislib-synced
PRESET ?= default

.PHONY: reproduce test site lock lock-check benchmark clean-build

$(UV):
	@if [ -z "$(PYTHON312)" ]; then \
	  echo "error: thesislib needs Python 3.12 and none was found (tried python3.12 on PATH and ~/.pyenv/versions/3.12.*)." >&2; \
	  echo "       Install Python 3.12 (e.g. 'pyenv install 3.12') or run: make PYTHON312=/path/to/python3.12 ..." >&2; \
	  exit 1; \
	elif ! version=$$("$(PYTHON312)" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null); then \
	  echo "error: PYTHON312=$(PYTHON312) does not run (not found or not a Python interpreter); thesislib needs Python 3.12." >&2; \
	  echo "       Point PYTHON312 at a Python 3.12 interpreter: make PYTHON312=/path/to/python3.12 ..." >&2; \
	  exit 1; \
	elif [ "$$version" != "3.12" ]; then \
	  echo "error: PYTHON312=$(PYTHON312) is Python $$version, the wrong version: thesislib needs Python 3.12." >&2; \
	  echo "       Point PYTHON312 at a Python 3.12 interpreter: make PYTHON312=/path/to/python3.12 ..." >&2; \
	  exit 1; fi
	"$(PYTHON312)" -m venv $(TOOLS)
	$(TOOLS)/bin/pip install -q "uv==$(UV_VERSION)"

$(STAMP): environment.lock pyproject.toml | $(UV)
	$(UV) venv -q --allow-existing --python "$(PYTHON312)" $(VENV)
	# bytecode compiled once at install: where PYTHONDONTWRITEBYTECODE is set (containers, CI)
	# every process would otherwise recompile torch's sources, ~10 s per import of torch alone
	$(UV) pip sync -q --require-hashes --compile-bytecode --python $(VENV)/bin/python environment.lock
	$(UV) pip install -q --no-deps --python $(VENV)/bin/python -e .
	touch $(STAMP)

reproduce: $(STAMP)
	$(VENV)/bin/python -m thesislib regenerate --preset $(PRESET)

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

site: $(STAMP)
	$(VENV)/bin/python -m thesislib site

benchmark: $(STAMP)
	$(VENV)/bin/python benchmarks/bench_foundation.py

lock: | $(UV)
	$(UV) pip compile pyproject.toml --universal --python-version 3.12 --generate-hashes --all-extras --no-emit-package triton -o environment.lock > /dev/null

lock-check: lock
	git diff --exit-code environment.lock

clean-build:
	rm -rf _build
