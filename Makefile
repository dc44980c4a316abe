# Set-up and the two everyday jobs. `make demo` and `make test` create .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

$(BIN)/strawberry-synth: pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first, pinned: anything else asking for torch would pull a multi-GB CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[render,train,dev,dask]'
	touch $@

venv: $(BIN)/strawberry-synth

demo: venv
	$(BIN)/strawberry-synth generate --out out/demo

test: venv
	$(BIN)/python -m pytest -q tests

lint: venv
	$(BIN)/ruff check .

.PHONY: venv demo test lint
