# The README's two commands are `make demo` (the main job) and `make test`.
# Both create the virtual environment and install the project on first use.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed-stamp

.PHONY: demo test lint bench proto clean sysdeps screenshots

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/lockup demo

lint: $(STAMP)
	$(BIN)/ruff check sim rig analysis twin tests benchmarks
	$(BIN)/ruff format --check sim rig analysis twin tests benchmarks
	$(BIN)/mypy sim rig analysis twin
	$(BIN)/lint-imports

# Debian packages some tests need (genuine GRBL behind socat, the DAQ firmware in simavr,
# the rerun viewer under Xvfb); without root they are reported missing and those tests skip.
sysdeps:
	tools/install-system-deps.sh

# The tests in two tiers (tools/run-tests; README, "Development"): the fast tier (every test
# not marked slow, under 2 minutes), then the slow tier. Each tier: the computing tests on
# pytest-xdist workers, then the realtime ones alone. Collecting no test at all is an error.
.PHONY: test-fast test-slow
test: sysdeps lint
	PYTEST=$(BIN)/pytest tools/run-tests all $(PYTEST_ARGS)

test-fast: sysdeps $(STAMP)
	PYTEST=$(BIN)/pytest tools/run-tests fast $(PYTEST_ARGS)

test-slow: sysdeps $(STAMP)
	PYTEST=$(BIN)/pytest tools/run-tests slow $(PYTEST_ARGS)

# The load-cell DAQ firmware for the Uno (rig/firmware/loadcell/build/loadcell.hex; needs gcc-avr).
.PHONY: firmware
firmware:
	$(MAKE) -C rig/firmware/loadcell

# The README's pictures of the review, looked at in rerun's own viewer under Xvfb (about
# 6 min on two cores): a 3-run test on the virtual rig and simulations of the same case
# with seeds 0-2, then every kind of .rrd (the review as it opens and at helical
# initiation, the replay at the first lock-up, the comparison of the runs and seeds).
.PHONY: screenshots
SHOTS = build/screenshots
screenshots: $(STAMP)
	rm -rf $(SHOTS) && mkdir -p $(SHOTS)
	$(BIN)/lockup demo --runs 3 --speedup 1 --output-dir $(SHOTS)
	for seed in 0 1 2; do \
	  $(BIN)/lockup simulate --set numerics.seed=$$seed -o $(SHOTS)/sim-D12-seed$$seed.mcap || exit 1; \
	done
	$(BIN)/python -m analysis.screenshots --recording $$(ls $(SHOTS)/demo-*.mcap | head -1) \
	  --sim $(SHOTS)/sim-D12-seed0.mcap --compare $(SHOTS)/sim-D12-seed*.mcap \
	  --width 1280 -o docs/images

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	$(BIN)/python benchmarks/run_all.py

proto: $(STAMP)
	$(BIN)/python -m sim.recording.proto.generate

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache build *.egg-info
