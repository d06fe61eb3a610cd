# The README's two commands: `make demo` and `make test`. `make demo` sets up .venv with the
# runtime set (requirements/runtime.txt) and runs the demo; `make test` adds the dev set
# (requirements/dev.txt) to the same .venv and runs lint, the type check and the tests.
VENV := .venv
PY := $(VENV)/bin/python

.PHONY: setup setup-dev demo test test-fast lint typecheck

setup:
	bash scripts/setup.sh

setup-dev:
	bash scripts/setup.sh dev

demo: setup
	$(VENV)/bin/cc-motiongen demo --out demo-out

# pytest exits 5 when it collects no test: that is a failure here, as is any other non-zero code.
test: lint typecheck
	$(PY) -m pytest -n 2 -q

# The lane a developer runs between edits: every test not marked slow (no subprocess training,
# torchrun, emulator or browser), no lint or type check. `make test` still runs everything.
test-fast: setup-dev
	$(PY) -m pytest -n 2 -q -m "not slow"

lint: setup-dev
	$(PY) -m ruff check src tests benchmarks
	$(PY) -m ruff format --check src tests benchmarks

typecheck: setup-dev
	$(PY) -m mypy
