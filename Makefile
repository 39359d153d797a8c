# edubal-drake: `make verify` (the main job) and `make test`.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out

.PHONY: venv test test-slow verify paper figures bench clean

venv: $(STAMP)

# Idempotent: re-installs only when pyproject.toml changes.
$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

test: venv
	$(PY) -m pytest -n 2

test-slow: venv
	$(PY) -m pytest -n 2 -m slow

paper: venv
	$(VENV)/bin/edubal paper --out $(OUT)

figures: venv
	MPLBACKEND=Agg $(PY) analysis/paper_figures.py --out $(OUT)

verify: paper figures

bench: venv
	$(PY) benchmarks/run.py

clean:
	rm -rf $(OUT) .pytest_cache build *.egg-info
