# graspq: `make demo` sets up and runs the pipeline on the tiny defaults; `make test` sets up and runs the tests;
# `make pretrained` runs the <= 2 h recipe (dataset -> models -> export -> evaluation -> card;
# docs/pretrained.md; the shipped pretrained/ came from its longer predecessor).
# Options: PRETRAINED_ARGS="--root DIR --workers 8" (see .venv/bin/python -m scripts.pretrained --help).
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= runs/demo
PRETRAINED_ARGS ?=

.PHONY: setup demo pretrained test lint bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev,ray]'
	touch $@

setup: $(VENV)/.installed

demo: setup
	$(PY) -m scripts.demo --out $(OUT)

pretrained: setup
	$(PY) -m scripts.pretrained $(PRETRAINED_ARGS)

test: setup
	$(PY) -m pytest -q tests; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

lint: setup
	$(VENV)/bin/ruff check .

clean:
	rm -rf runs .pytest_cache
