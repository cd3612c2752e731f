# orso-warp: the two set-up commands are `make install` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# torch: on a machine without CUDA the CPU build is enough (and a small download where a local wheel
# is offered); with CUDA, take the default CUDA build. Override with `make install TORCH=...`.
TORCH ?= $(shell if command -v nvidia-smi >/dev/null 2>&1; then echo "torch>=2.11"; else echo "torch==2.13.0"; fi)
TASK ?= humanoid
ARGS ?=

.PHONY: install test lint train bench-sim bench-train bench-bank bench-mcap clean

install:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip
	$(BIN)/python -m pip install "$(TORCH)"
	$(BIN)/python -m pip install -e ".[test]"
	$(BIN)/orso-warp --help > /dev/null && echo "installed: $(BIN)/orso-warp"

test:
	$(BIN)/python -m pytest -q -ra

lint:
	$(BIN)/ruff check orso_warp envs rewards experiments tests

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
	rm -rf runs/ .pytest_cache build *.egg-info
