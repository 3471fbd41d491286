# vsenvs: every target creates .venv if it is absent and installs what it needs into it.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test test-claims test-slow train bench lint docs clean

$(PY):
	$(PYTHON) -m venv $(VENV)

# torch is pinned to the CPU build first, so that the project's torch range installs nothing more.
$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev]"
	$(PY) -m vsenvs.compile --quiet
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -q

# The baselines' measured claims (docs/baselines.md#claims), over their seeds; CI runs it after `make test`.
test-claims: $(STAMP)
	$(PY) -m pytest -q -m claims tests/baselines/test_baseline_claims.py

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

train: $(STAMP)
	$(PY) train.py

bench: $(STAMP)
	$(PY) -m pip install --quiet -e ".[dev,bench]"
	$(VENV)/bin/vsenvs speed --json runs/speed.json

lint: $(STAMP)
	$(PY) -m ruff check .

# The documentation site (MkDocs, Material theme, API pages from the docstrings), built offline into site/; strict
# mode fails on any warning (a broken link or anchor, a docstring mkdocstrings cannot read).
docs: $(STAMP)
	$(PY) -m mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) build dist site *.egg-info .pytest_cache .ruff_cache
