# Two set-up commands for a fresh machine: `make run` and `make test`.
# Each creates .venv on first use (or when pyproject.toml changes) and installs the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
RUN_ARGS ?= --duration 20

.PHONY: run sim test test-socketcan lint bench clean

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

# tests/socketcan on the kernel's CAN stack: the host's kernel has none, so they run in a QEMU VM with
# vcan0 (docs/drivers.md, "Testing on SocketCAN"). Exit 77 is "the VM could not start": it fails the
# target unless WMR_SOCKETCAN_OPTIONAL=1. Hypothesis's plugin is off in the VM: it costs 10+ s there.
# What the VM's tests leave in $WMR_VM_OUT (a recording, a candump log) is checked on the host after.
VM_OUT := .cache/socketcan-vm-out
test-socketcan: $(STAMP)
	@skip=$$(mktemp); rc=0; rm -rf $(VM_OUT); \
	$(BIN)/python tests/socketcan/vm/run_in_vm.py --timeout 480 --skip-reason-file $$skip --out $(VM_OUT) -- \
	    $(BIN)/python -m pytest tests/socketcan -q -p no:cacheprovider -p no:hypothesispytest --durations=6 \
	    --ignore=tests/socketcan/host || rc=$$?; \
	reason=$$(cat $$skip); rm -f $$skip; \
	if [ $$rc -eq 77 ]; then \
	    echo "test-socketcan: SKIPPED ($$reason)"; \
	    [ "$${WMR_SOCKETCAN_OPTIONAL:-}" = 1 ] && exit 0; \
	    echo "test-socketcan: a skip fails here (WMR_SOCKETCAN_OPTIONAL=1 allows it)"; exit 1; \
	fi; [ $$rc -eq 0 ] || exit $$rc; \
	echo "test-socketcan: on the host, what the VM left in $(VM_OUT):"; \
	WMR_VM_OUT=$(VM_OUT) $(BIN)/python -m pytest tests/socketcan/host -q -p no:cacheprovider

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
