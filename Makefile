# The two commands of the README: `make demo` (set up and run the main job) and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: demo test test-slow lint format bench install

# Creates .venv (seeing the system's packages, so an existing torch is kept), installs the
# CPU build of torch only when none is importable, then the project itself.
$(BIN)/simdepth: pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv --system-site-packages $(VENV)
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/pip install --quiet "torch==2.13.0"
	$(BIN)/pip install --quiet -e ".[dev,fast]"
	touch $@

install: $(BIN)/simdepth

demo: install
	$(BIN)/simdepth demo --out demo_out

# One OpenMP thread per process: tests run several torch processes at once (subprocess CLI
# runs, DDP, data-loader workers), and on 2 cores OpenMP threads that wait on each other
# make every step many times slower.
# Two pytest-xdist workers use both cores of the 2-core machines CI runs on (0: one process).
TEST_WORKERS ?= 2

test: install
	OMP_NUM_THREADS=$${OMP_NUM_THREADS:-1} $(BIN)/python -m pytest -q -m "not slow" \
		-n $(TEST_WORKERS) --durations=15

test-slow: install
	OMP_NUM_THREADS=$${OMP_NUM_THREADS:-1} $(BIN)/python -m pytest -q -n $(TEST_WORKERS)

lint: install
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

format: install
	$(BIN)/ruff format . && $(BIN)/ruff check --fix .

bench: install
	$(BIN)/python -m benchmarks.bench_render
