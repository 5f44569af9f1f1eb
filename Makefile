# The two commands of the README. Each runs the set-up first (seconds when nothing changed).
#   make demo   the main job: the paper's run through the whole rig, SSE table and plots
#   make test   lint (ruff), a type check of the core (mypy), then the test suite: what CI runs
VENV ?= .venv
ENV := . $(VENV)/maryland.env
OUT ?= results/demo

.PHONY: setup demo test lint bench

setup:
	@bash scripts/setup.sh

demo: setup
	@$(ENV) && maryland demo --out $(OUT)

test: setup lint
	@$(ENV) && python -m pytest test -q -p no:cacheprovider

lint: setup
	@$(ENV) && python -m ruff check --quiet . && python -m mypy --no-error-summary

bench: setup
	@$(ENV) && for b in bench/bench_*.py; do echo "== $$b"; python $$b || exit 1; done
