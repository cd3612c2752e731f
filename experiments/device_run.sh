#!/usr/bin/env bash
# The GPU benchmark session (see docs/benchmarks.md): run from the repo root on the device machine,
# after `source /root/orso-stash/setup.sh`. Each part is time-boxed and tees into OUT_DIR, so a
# session cut short still returns what finished. Order: cheapest check first, then by priority.
# Usage: bash experiments/device_run.sh OUT_DIR
set -u
out=${1:?out dir}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/card.txt"
date -u | tee -a "$out/card.txt"
# 1. the batched bank's CUDA paths (graphs included) against stock rsl-rl: no simulator, seconds
timeout 120 python -m pytest -q -x tests/test_batched_bank.py -p no:cacheprovider 2>&1 | tail -15 | tee "$out/test_bank_cuda.txt"
# 2. the bank alone on synthetic data (issue 6 goals)
timeout 90 python experiments/bench_bank.py --device cuda --iters 10 2>&1 | tee "$out/bench_bank.txt"
# 3. the whole ORSO loop on humanoid, 4096 envs (issues 3 and 6)
timeout 240 python experiments/bench_train.py --ks 8 16 --steps 3 --warmup 2 2>&1 | tee "$out/bench_train.txt"
# 4. env loop vs physics only (issue 2): humanoid first, it is the main task
timeout 200 python experiments/bench_sim.py --tasks humanoid ant cartpole --steps 200 2>&1 | tee "$out/bench_sim.txt"
