# The two commands of the README. Each runs the set-up first (seconds when nothing changed).
#   make demo   the main job: the paper's run through the whole rig, SSE table and plots
#   make test   lint (ruff), a type check (mypy), then the test suite in parallel: what CI runs
#   make test-portable   the core tests again under another OpenBLAS kernel and under numba's
#               generic CPU target (CI runs it after `make test`)
VENV ?= .venv
ENV := . $(VENV)/maryland.env
OUT ?= results/demo
# pytest-xdist workers (setup.cfg's addopts: one per core); each test leases a DDS domain of its own
TEST_WORKERS ?= auto
PYTEST := python -m pytest -q -n $(TEST_WORKERS)

.PHONY: setup demo test test-portable lint bench

setup:
	@bash scripts/setup.sh

demo: setup
	@$(ENV) && maryland demo --out $(OUT)

# the kernels are compiled into numba's cache once, before the workers start
test: setup lint
	@$(ENV) && python -m maryland_sim.loop.precompile && $(PYTEST) --durations=15 test

# the other kernel is chosen against the one OpenBLAS runs, a machine's own OPENBLAS_CORETYPE
# included (an image may set Haswell on a CPU with AVX-512), among those the CPU's flags allow
test-portable: setup
	@$(ENV) && kernel=$$(python scripts/other_openblas_kernel.py) && \
	  echo "[test-portable] the core tests under OPENBLAS_CORETYPE=$$kernel (OpenBLAS runs $${OPENBLAS_CORETYPE:-its own pick} here)" && \
	  OPENBLAS_CORETYPE=$$kernel $(PYTEST) test/core
	@$(ENV) && echo "[test-portable] the core tests under NUMBA_CPU_NAME=generic" && \
	  export NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR=$(VENV)/.numba-cache-generic && \
	  python -m maryland_sim.loop.precompile && $(PYTEST) test/core

lint: setup
	@$(ENV) && python -m ruff check --quiet . && python -m mypy --no-error-summary

bench: setup
	@$(ENV) && for b in bench/bench_*.py; do echo "== $$b"; python $$b || exit 1; done
