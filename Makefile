# Two commands a newcomer needs: `make run` and `make test`. Both build .venv from nothing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench reproduce clean

$(STAMP): pyproject.toml
	@echo "==> creating $(VENV) and installing pneuwrex with its dev extras"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev,bench]'
	@touch $(STAMP)

run: $(STAMP)
	@echo "==> pneuwrex serve: console on http://127.0.0.1:8000, simulated rig, SQLite in ./data"
	$(BIN)/pneuwrex serve --demo

test: $(STAMP)
	$(BIN)/ruff check .
	@# pytest exits 5 when it collects no test: report it, do not fail.
	$(BIN)/python -m pytest -n 2 -q; rc=$$?; if [ $$rc -eq 5 ]; then echo 'no tests collected'; exit 0; fi; exit $$rc

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: $(STAMP)
	$(BIN)/pneuwrex bench

reproduce: $(STAMP)
	$(BIN)/pneuwrex reproduce --out artifacts/reproduce

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache artifacts
