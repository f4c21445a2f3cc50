# woodctl: the two set-up commands are `make demo` and `make test`.
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LINT_STAMP := $(VENV)/.installed-lint
BENCH_ARGS ?=

.PHONY: demo test hil-vcan bench lint figures clean venv

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet -e '.[test,bench]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/woodctl demo

test: $(STAMP)
	$(VPY) -m pytest -q tests hil

hil-vcan: $(STAMP)
	bash hil/vcan/run.sh

# every bench/bench_*.py as a subprocess; BENCH_ARGS=--quick finishes in a few minutes (bench/README.md)
bench: $(STAMP)
	$(VPY) bench/run_all.py $(BENCH_ARGS)

$(LINT_STAMP): $(STAMP) pyproject.toml
	$(VPY) -m pip install --quiet -e '.[test,bench,lint]'
	touch $(LINT_STAMP)

# ruff (lint + format check) and mypy on woodctl/, configured in pyproject.toml
lint: $(LINT_STAMP)
	$(VENV)/bin/ruff check woodctl
	$(VENV)/bin/ruff format --check woodctl
	$(VENV)/bin/mypy woodctl

# the README's pictures under docs/figures/, from seeded inputs (bench/figures.py --help)
figures: $(STAMP)
	$(VPY) bench/figures.py --out docs/figures

clean:
	rm -rf $(VENV) build *.egg-info
