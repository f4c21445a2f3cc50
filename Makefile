# woodctl: the two set-up commands are `make demo` and `make test`.
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LINT_STAMP := $(VENV)/.installed-lint
BENCH_ARGS ?=

.PHONY: demo test timing hil-vcan bench lint figures clean venv

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet -e '.[test,bench]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/woodctl demo

test: $(STAMP)
	$(VPY) -m pytest -q -m "not rt1ms" tests hil

# the 1 ms timing tests (pytest marker rt1ms; docs/results.md "1 ms under the per-deadline rule")
timing: $(STAMP)
	$(VPY) -m pytest -q -m rt1ms hil

hil-vcan: $(STAMP)
	bash hil/vcan/run.sh

# every bench/bench_*.py as a subprocess; BENCH_ARGS=--quick finishes in a few minutes (bench/README.md)
bench: $(STAMP)
	$(VPY) bench/run_all.py $(BENCH_ARGS)

$(LINT_STAMP): $(STAMP) pyproject.toml
	$(VPY) -m pip install --quiet -e '.[test,bench,lint]'
	touch $(LINT_STAMP)

# ruff (lint + format check) and mypy on woodctl/ and bench/ (settings in pyproject.toml), then the house rules ruff does
# not check (function/module length, import cycles, lean imports, pointers outside the repository:
# tools/check_layout.py); every step runs, then lint fails if any did
LINT_PATHS := woodctl tools bench/*.py
lint: $(LINT_STAMP)
	@status=0; \
	$(VENV)/bin/ruff check $(LINT_PATHS) || status=1; \
	$(VENV)/bin/ruff format --check $(LINT_PATHS) || status=1; \
	$(VENV)/bin/mypy woodctl || status=1; \
	MYPYPATH=bench:hil $(VENV)/bin/mypy --explicit-package-bases --follow-imports=silent bench || status=1; \
	$(VPY) tools/check_layout.py || status=1; \
	exit $$status

# the README's pictures under docs/figures/, from seeded inputs (bench/figures.py --help)
figures: $(STAMP)
	$(VPY) bench/figures.py --out docs/figures

clean:
	rm -rf $(VENV) build *.egg-info
