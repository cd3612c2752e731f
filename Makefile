# orso-warp: the two set-up commands are `make install` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
LOCK := requirements/lock.txt
# torch is chosen per machine and is the one package the lock leaves out: without CUDA the tested CPU
# build (requirements/torch.txt; a small download where a local wheel is offered), with CUDA a CUDA
# build in pyproject.toml's range. Override with `make install TORCH=...`.
TORCH_CPU := $(shell grep -v '^\#' requirements/torch.txt)
TORCH ?= $(shell if command -v nvidia-smi >/dev/null 2>&1; then echo "torch>=2.11,<3"; else echo "$(TORCH_CPU)"; fi)
PIP_TOOLS := pip-tools==7.7.0
LOCK_VENV := .venv-lock
TASK ?= humanoid
ARGS ?=

.PHONY: install lock upgrade test lint train bench-sim bench-train bench-bank bench-mcap clean

# A fresh venv every time (--clear): nothing left from an earlier install can hide a missing pin.
# Every package but torch comes from the lock (-c), the build backend included (--no-build-isolation).
install:
	$(PYTHON) -m venv --clear $(VENV)
	$(BIN)/python -m pip install -q -c $(LOCK) pip setuptools wheel
	$(BIN)/python -m pip install -c $(LOCK) "$(TORCH)"
	$(BIN)/python -m pip install -c $(LOCK) --no-build-isolation -e ".[test]"
	$(BIN)/python -m pip check
	$(BIN)/python -m pytest -q -p no:cacheprovider tests/test_lock.py
	$(BIN)/orso-warp --help > /dev/null && echo "installed: $(BIN)/orso-warp"

# Re-resolve the lock after a change to pyproject.toml, keeping every pin that still fits.
# `make lock LOCK_ARGS=--upgrade` (what `make upgrade` does) moves every package to its newest allowed version.
lock:
	$(PYTHON) -m venv --clear $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install -q "$(PIP_TOOLS)"
	$(LOCK_VENV)/bin/pip-compile -q --extra test --strip-extras --unsafe-package torch --constraint requirements/torch.txt \
	    --no-emit-index-url --no-emit-find-links --annotation-style line $(LOCK_ARGS) \
	    --output-file $(LOCK) pyproject.toml requirements/tools.in

# The newest allowed set, installed fresh and tested: commit requirements/lock.txt if `make test` passes.
upgrade:
	$(MAKE) lock LOCK_ARGS=--upgrade
	$(MAKE) install
	$(MAKE) lint
	$(MAKE) test
	git diff --stat -- $(LOCK)

test:
	$(BIN)/python -m pytest -q -ra

lint:
	$(BIN)/ruff check orso_warp envs rewards experiments tests docs/reacher2d

train:
	$(BIN)/orso-warp train --task $(TASK) $(ARGS)

bench-sim:
	$(BIN)/python experiments/bench_sim.py $(ARGS)

bench-train:
	$(BIN)/python experiments/bench_train.py $(ARGS)

bench-bank:
	$(BIN)/python experiments/bench_bank.py $(ARGS)

bench-mcap:
	$(BIN)/python experiments/bench_mcap.py $(ARGS)

clean:
	rm -rf runs/ .pytest_cache build *.egg-info $(LOCK_VENV)
