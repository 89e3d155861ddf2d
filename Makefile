# rlgrad: every target creates and uses its own virtualenv in .venv.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
EXTRAS := dev,box2d,report,video,export,sweep,fast,mlflow,wandb

.DEFAULT_GOAL := help
.PHONY: help setup train test test-fast smoke lint bench bench-compare bench-zoo clean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

setup: $(STAMP) ## create .venv and install rlgrad with every extra (idempotent)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# The CPU build of torch first: any other torch request would pull a multi-GB CUDA build.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e ".[$(EXTRAS)]"
	touch $(STAMP)

train: setup ## train the default A2C on CartPole-v1 until it is solved
	$(BIN)/rlgrad train stop_return=solved

# Two pytest workers (the machine's two cores); each takes whole modules, so a module's shared
# fixture (a sweep, a pair of gloo workers) is built once.
PYTEST := $(BIN)/python -m pytest -n 2 --dist loadscope

test: setup ## run the whole test suite, slow learning checks included
	$(PYTEST)

test-fast: setup ## the test suite without the slow learning checks
	$(PYTEST) -m "not slow"

smoke: setup ## a few-second run of every algorithm
	for algo in reinforce a2c nstep da2c; do $(BIN)/rlgrad train algo=$$algo experiment=smoke || exit 1; done
	$(BIN)/rlgrad train algo=reinforce parallel=async experiment=smoke

lint: setup ## ruff
	$(BIN)/ruff check rlgrad tests benchmarks hydra_plugins

bench: setup ## time-to-solve, parallel scaling and start-up benchmarks (minutes)
	$(BIN)/python benchmarks/time_to_solve.py
	$(BIN)/python benchmarks/scaling.py
	$(BIN)/python benchmarks/startup.py

bench-zoo: setup ## rlgrad's presets vs rl-baselines3-zoo's A2C table (about 12 minutes; writes benchmarks/results/)
	$(BIN)/python benchmarks/zoo.py

bench-compare: setup ## rlgrad vs Stable-Baselines3's A2C, side by side (several minutes)
	# The bench extra (stable-baselines3) is for this target alone. torch==2.13.0 holds the CPU build:
	# should SB3 ever ask for another torch, pip fails instead of pulling a multi-GB CUDA build.
	$(BIN)/python -m pip install --quiet -e ".[bench]" torch==2.13.0
	$(BIN)/python benchmarks/compare.py

clean: ## remove outputs and caches (keeps .venv)
	rm -rf outputs multirun .pytest_cache .ruff_cache
	find . -name __pycache__ -type d -prune -not -path './.venv/*' -exec rm -rf {} +
