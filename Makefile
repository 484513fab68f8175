# Two commands do everything on a fresh machine with Python 3.11:
#   make run    set up .venv (first time) and run the main job
#   make test   set up .venv (first time) and run the whole test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test check setup clean bench

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# uv installs the same packages in seconds (pip took a minute); pip if uv cannot be had.
	# --compile-bytecode: uv writes no .pyc by default, and with PYTHONDONTWRITEBYTECODE set
	# (as on this project's machines) every process then compiled scipy, pymavlink, ... from
	# source again: 4 s before `import gcs.planning` returned, in every flight and stub process
	($(BIN)/pip install --quiet uv && $(BIN)/uv pip install --python $(BIN)/python --quiet --compile-bytecode \
		-e '.[test]') || $(BIN)/pip install --quiet -e '.[test]'
	# our own modules too (an edit later is compiled in memory, as Python does for a stale .pyc)
	$(BIN)/python -m compileall -q gcs sitl_stub px4wire tests benchmarks > /dev/null
	# compile the numba kernels once now (cached on disk): compiling holds the GIL for
	# seconds, which a first sped-up flight would feel as a stalled link
	$(BIN)/gcs warm > /dev/null
	touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(BIN)/gcs fly missions/paper.json

# the whole suite, in two parts: the tests that fly nothing on two workers (nothing in them
# is timed), then every flight (stub, real PX4, benchmarks) one after the other, alone on the
# cores; both parts run, and either failing fails the target
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -n 2 --dist worksteal -m "not flight and not px4" --durations=10; first=$$?; \
	$(BIN)/python -m pytest -q -m "flight or px4" --durations=15; second=$$?; \
	test $$first -eq 0 -a $$second -eq 0

# the edit loop's tier: the linters and the tests that fly nothing and compute nothing long,
# on two workers (nothing here is timed, so they may share the cores)
check: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -n 2 --dist worksteal -m "not flight and not slow and not px4" --durations=5

bench: $(STAMP)
	$(BIN)/python benchmarks/plan.py
	$(BIN)/python benchmarks/stub.py
	$(BIN)/python benchmarks/sim.py
	$(BIN)/python benchmarks/faults.py
	$(BIN)/python benchmarks/fly.py
	$(BIN)/python benchmarks/receive.py
	$(BIN)/python benchmarks/profile_fly.py
	$(BIN)/python benchmarks/sweep.py --seeds 10
	$(BIN)/python benchmarks/web.py

clean:
	rm -rf $(VENV) runs .pytest_cache .hypothesis .mypy_cache .ruff_cache
