# cornersim: the two commands a newcomer needs are `make demo` and `make test`.
# Both set everything up first (virtual environment, project install, a usable libLLVM).

PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-all lint bench clean

setup: $(STAMP)
	@bash tools/ensure_llvm.sh

$(STAMP): pyproject.toml
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

demo: setup
	$(VENV)/bin/cornersim demo

# One pytest worker per core (pytest-xdist); a file's tests stay on one worker, so module
# fixtures (small reference datasets) are built once.
PYTEST_WORKERS ?= auto

test: setup
	$(VENV)/bin/python -m pytest -n $(PYTEST_WORKERS) --dist loadfile

test-all: setup
	$(VENV)/bin/python -m pytest -n $(PYTEST_WORKERS) --dist loadfile -m "slow or not slow"

lint: setup
	$(VENV)/bin/ruff check solver cornersim tests benchmarks

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
