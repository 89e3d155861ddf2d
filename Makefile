# rlgrad: every target creates and uses its own virtualenv in .venv.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
EXTRAS := dev,box2d,report,video,export,sweep,fast,atari,minatar,mujoco,mlflow,wandb,docs
LOCK := requirements/lock.txt
LOCK_VENV := .venv-lock
LATEST := .venv-latest
# The SB3 side of benchmarks/compare.py: the lock plus stable-baselines3, apart from .venv (which
# stays exactly the lock, as setup checks).
BENCH_VENV := .venv-bench
BENCH_STAMP := $(BENCH_VENV)/.installed-stamp
COMMA := ,

.DEFAULT_GOAL := help
.PHONY: help setup lock test-latest train test test-fast smoke lint typecheck docs check bench bench-venv bench-compare bench-zoo bench-pixels clean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

setup: $(STAMP) ## create .venv and install exactly requirements/lock.txt, then rlgrad (idempotent)

# The lock pins every package of rlgrad and the extras above, for Python 3.11 on Linux x86-64.
$(STAMP): pyproject.toml $(LOCK)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	# The CPU build of torch first, alone: any other torch request would pull a multi-GB CUDA build.
	$(BIN)/python -m pip install --quiet --no-deps torch==2.13.0
	$(BIN)/python -m pip install --quiet --no-deps -r $(LOCK)
	# A venv made from an older lock keeps packages the new one dropped: they go.
	$(BIN)/python tools/check_lock.py --surplus $(LOCK) | xargs -r $(BIN)/python -m pip uninstall --quiet -y
	$(BIN)/python -m pip install --quiet --no-deps -e .
	$(BIN)/python -m pip check
	$(BIN)/python tools/check_lock.py $(LOCK)
	touch $(STAMP)

lock: ## regenerate requirements/lock.txt from pyproject's ranges (run make test-latest first)
	test -x $(LOCK_VENV)/bin/pip-compile || ($(PYTHON) -m venv $(LOCK_VENV) && \
		$(LOCK_VENV)/bin/python -m pip install --quiet pip-tools==7.7.0)
	$(LOCK_VENV)/bin/pip-compile --quiet --upgrade --strip-extras --allow-unsafe --no-emit-find-links \
		--no-emit-index-url $(foreach e,$(subst $(COMMA), ,$(EXTRAS)),--extra $(e)) \
		--constraint requirements/torch-cpu.txt --output-file $(LOCK) pyproject.toml
	rm -f $(STAMP)

test-latest: ## the whole suite on the newest versions pyproject allows, in .venv-latest (the drift check)
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install --quiet --upgrade pip
	$(LATEST)/bin/python -m pip install --quiet torch==2.13.0
	$(LATEST)/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -e ".[$(EXTRAS)]"
	$(LATEST)/bin/python -m pip freeze --exclude-editable > $(LATEST)/freeze.txt
	$(LATEST)/bin/python -m pytest -n 2 --dist loadscope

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
	for algo in reinforce a2c nstep da2c ppo; do $(BIN)/rlgrad train algo=$$algo experiment=smoke || exit 1; done
	$(BIN)/rlgrad train algo=ppo env=minatar experiment=smoke algo.batch_size=64
	$(BIN)/rlgrad train algo=reinforce parallel=async experiment=smoke

lint: setup ## ruff
	$(BIN)/ruff check rlgrad tests benchmarks hydra_plugins tools

typecheck: setup ## mypy on rlgrad/
	$(BIN)/mypy rlgrad hydra_plugins

# CI passes GEN_DOCS=--check: a stale docs/configuration.md fails instead of being written anew.
GEN_DOCS ?=
docs: setup ## the documentation site: the generated pages, then mkdocs build --strict (into site/)
	$(BIN)/python tools/gen_docs.py $(GEN_DOCS)
	# Material prints a notice about MkDocs 2 at every build: not ours to act on, so it is muted.
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

bench: setup ## time-to-solve, parallel scaling, start-up and PPO step-cost benchmarks (minutes)
	$(BIN)/python benchmarks/time_to_solve.py
	$(BIN)/python benchmarks/scaling.py
	$(BIN)/python benchmarks/startup.py
	$(BIN)/python benchmarks/step_cost.py

# make bench-zoo ZOO_ALGO=ppo: the PPO presets vs the zoo's PPO table (benchmarks/results/zoo_ppo.md).
ZOO_ALGO ?= a2c
bench-zoo: setup ## rlgrad's presets vs rl-baselines3-zoo's table, A2C (ZOO_ALGO=ppo: PPO) (A2C: about 12 minutes)
	$(BIN)/python benchmarks/zoo.py --algo $(ZOO_ALGO)

bench-venv: $(BENCH_STAMP) ## create .venv-bench: the lock plus stable-baselines3, for compare.py's SB3 side

$(BENCH_STAMP): pyproject.toml $(LOCK)
	test -x $(BENCH_VENV)/bin/python || $(PYTHON) -m venv $(BENCH_VENV)
	# As setup: the CPU build of torch first, alone, then the lock as it is.
	$(BENCH_VENV)/bin/python -m pip install --quiet --no-deps torch==2.13.0
	$(BENCH_VENV)/bin/python -m pip install --quiet --no-deps -r $(LOCK)
	# torch==2.13.0 holds the CPU build: should SB3 ever ask for another torch, pip fails instead
	# of pulling a multi-GB CUDA build.
	$(BENCH_VENV)/bin/python -m pip install --quiet "stable-baselines3>=2.3" "sb3-contrib>=2.3" torch==2.13.0
	$(BENCH_VENV)/bin/python -m pip check
	touch $(BENCH_STAMP)

# make bench-compare COMPARE_ALGO=ppo: rlgrad's PPO presets vs SB3's PPO (benchmarks/results/compare_ppo.md).
COMPARE_ALGO ?= a2c
bench-compare: setup bench-venv ## rlgrad vs Stable-Baselines3 side by side, A2C (COMPARE_ALGO=ppo: PPO) (several minutes)
	# rlgrad runs in .venv, SB3 in .venv-bench.
	$(BIN)/python benchmarks/compare.py --algo $(COMPARE_ALGO) --sb3-python $(BENCH_VENV)/bin/python

bench-pixels: setup bench-venv ## MinAtar from pixels: CNN PPO over 3 seeds, the MLP control, SB3 on the same seeds and side by side (about an hour)
	$(BIN)/python benchmarks/pixels.py --seeds 3 --variants ppo-cnn ppo-mlp --random --sb3-python $(BENCH_VENV)/bin/python --sb3-full

clean: ## remove outputs and caches (keeps .venv)
	rm -rf outputs multirun site docs/benchmarks/results .pytest_cache .ruff_cache
	find . -name __pycache__ -type d -prune -not -path './.venv/*' -exec rm -rf {} +
