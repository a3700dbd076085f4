# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-all lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first and pinned: on these machines 2.13.0 is a local CPU build; anything else downloads GBs.
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/convoy demo $(ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest -q --durations=25 $(ARGS)

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m '' $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check convoy tests
	$(BIN)/ruff format --check convoy tests

bench: $(STAMP)
	$(BIN)/convoy bench transport --format json
	$(BIN)/convoy bench render --format json
	$(BIN)/convoy bench detect --format json
	$(BIN)/convoy bench agent --format json

clean:
	rm -rf $(VENV) build *.egg-info
