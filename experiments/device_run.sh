#!/usr/bin/env bash
# The GPU benchmark session (see docs/benchmarks.md): run from the repo root on the device machine,
# after `source /root/orso-stash/setup.sh`. Each part is time-boxed and tees into OUT_DIR, so a
# session cut short still returns what finished. Humanoid first: its kernels compile once (~1 min)
# and the on-disk Warp cache serves every later part.
# Usage: bash experiments/device_run.sh OUT_DIR
set -u
out=${1:?out dir}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/card.txt"
date -u | tee -a "$out/card.txt"
# 1. env loop vs physics only on humanoid (issue 2)
timeout 150 python experiments/bench_sim.py --tasks humanoid --steps 200 2>&1 | tee "$out/bench_sim_humanoid.txt"
# 2. the whole ORSO loop on humanoid, 4096 envs: one learner, single, split, batched bank (issues 3, 6)
timeout 200 python experiments/bench_train.py --ks 8 16 --steps 3 --warmup 2 2>&1 | tee "$out/bench_train.txt"
# 3. the batched bank's CUDA paths (graphs included) against stock rsl-rl, then the bank alone
timeout 90 python -m pytest -q -x tests/test_batched_bank.py -p no:cacheprovider 2>&1 | tail -15 | tee "$out/test_bank_cuda.txt"
timeout 60 python experiments/bench_bank.py --device cuda --iters 10 2>&1 | tee "$out/bench_bank.txt"
# 4. the other tasks (each compiles its own kernels)
timeout 150 python experiments/bench_sim.py --tasks ant cartpole --steps 200 2>&1 | tee "$out/bench_sim_other.txt"
