# The README's two commands. Both create .venv on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: up test venv clean-venv

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch 2.13.0 (CPU build on this disk) is the train extra; the tests exercise training too
	$(BIN)/pip install -q -e '.[test,train]'
	touch $(STAMP)

venv: $(STAMP)

up: $(STAMP)
	$(BIN)/lostcargo up

test: $(STAMP)
	$(BIN)/python tests/system_deps.py
	$(BIN)/python -m pytest -q

clean-venv:
	rm -rf $(VENV)
