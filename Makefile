# Two targets a new user needs: `make demo` (set up + main job) and `make test` (set up + tests).
# `make docs` builds the documentation site into site/ (--strict: a broken link fails it).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# pytest's worker processes (pytest-xdist); whole files go to one worker, so a file's fixtures
# are built once
TEST_WORKERS ?= 2
DOCS_STAMP := $(VENV)/.docs-installed

.PHONY: demo test lint bench docs clean clean-numba

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test,panda]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/ftaic reproduce --out results/reproduce

lint: $(STAMP)
	$(BIN)/ruff check src tests examples docs
	$(BIN)/mypy src

test: lint
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

bench: $(STAMP)
	$(BIN)/ftaic bench --json benchmarks/latest.json

# the same .venv, with the docs extras added (mkdocs, Material, mkdocstrings) at the pinned versions
$(DOCS_STAMP): $(STAMP) pyproject.toml constraints.txt
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test,panda,docs]'
	touch $(DOCS_STAMP)

# NO_MKDOCS_2_WARNING: Material's banner about its successor, printed on every build
docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) results site .pytest_cache .mypy_cache .ruff_cache

# numba's cache misses changes of inlined callees in other files (docs/performance.md)
clean-numba:
	find src -name '*.nbi' -delete
	find src -name '*.nbc' -delete
