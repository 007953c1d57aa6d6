# Two set-up commands for a fresh machine: `make run` and `make test`.
# Each creates .venv on first use (or when pyproject.toml changes) and installs the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
RUN_ARGS ?= --duration 20

.PHONY: run sim test lint bench clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "wmr-runtime needs Python >= 3.11")'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,plot]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/wmr run $(RUN_ARGS)

sim: $(STAMP)
	$(BIN)/wmr sim --paper

test: $(STAMP)
	$(BIN)/python -m pytest -q

# mypy cannot follow the installed wmr.* mapping (an import hook): it reads .typing/wmr, a tree of
# links to the top-level folders laid out as they are installed.
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	@mkdir -p .typing/wmr
	@for d in configs control drivers runtime; do ln -sfn ../../$$d .typing/wmr/$$d; done
	@for f in __init__.py __main__.py py.typed; do ln -sfn ../../wmr/$$f .typing/wmr/$$f; done
	$(BIN)/mypy

# Every benchmark prints a table and TARGET MET/MISSED; '-' lets the others run when one misses.
bench: $(STAMP)
	-$(BIN)/python -m bench.controller_step
	-$(BIN)/python -m bench.sim_speed
	-$(BIN)/python -m bench.sim_speed --vs-naive
	-$(BIN)/python -m bench.montecarlo
	-$(BIN)/python -m bench.tick_compute
	-$(BIN)/python -m bench.tick_tail
	-$(BIN)/python -m bench.loop_latency
	-$(BIN)/python -m bench.telemetry
	-$(BIN)/python -m bench.recording
	-$(BIN)/python -m bench.replay
	-$(BIN)/python -m bench.stopping
	-$(BIN)/python -m bench.rejection
	-$(BIN)/python -m bench.estimator_smoothing
	-$(BIN)/python -m bench.paths

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache .typing
