#!/usr/bin/env bash
# The GPU benchmark session (see docs/benchmarks.md): run from the repo root on the device machine,
# after `source /root/orso-stash/setup.sh`. Each part is time-boxed and tees into OUT_DIR, so a
# session cut short still returns what finished. Each model's kernels compile once (~30-60 s) and
# the on-disk Warp cache serves every later part.
# A device call runs at most 10 minutes, so the session is two parts, one call each (part 1 first).
# Usage: bash experiments/device_run.sh OUT_DIR [1|2]   (default: both, for a host without that limit)
set -u
out=${1:?out dir}
part=${2:-all}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/card.txt"
date -u | tee -a "$out/card.txt"
if [ "$part" != 2 ]; then
# 0. the env step captured as CUDA graphs equals the eager step (CUDA-only tests; compiles cartpole, ant)
timeout 150 python -m pytest -q -x tests/test_step_graphs.py -p no:cacheprovider 2>&1 | tail -15 | tee "$out/test_step_graphs.txt"
# 1. env loop vs physics only (issue 2): cartpole, ant (kernels cached by step 0), then humanoid
timeout 300 python experiments/bench_sim.py --tasks cartpole ant humanoid --steps 200 2>&1 | tee "$out/bench_sim.txt"
# 1b. a short ORSO run with the defaults: `orso-warp train --task humanoid --n-iters 40 --budget 2
#     --iters-per-step 4`, called from Python because the device image has no tyro (the CLI's parser)
timeout 150 python -c "import sys; from orso_warp.orso import Orso, OrsoConfig
print(Orso(OrsoConfig(task='humanoid', n_iters=40, budget=2, iters_per_step=4, progress=False, run_dir=sys.argv[1])).run())" \
  "$out/train_humanoid" 2>&1 | tail -25 | tee "$out/train_humanoid.txt"
fi
if [ "$part" != 1 ]; then
# 2. the whole ORSO loop on humanoid, 4096 envs: one learner, single, split, batched bank (issues 3, 6)
timeout 200 python experiments/bench_train.py --ks 8 16 --steps 3 --warmup 2 2>&1 | tee "$out/bench_train.txt"
# 3. the batched bank's CUDA paths (graphs included) against stock rsl-rl, then the bank alone
timeout 90 python -m pytest -q -x tests/test_batched_bank.py -p no:cacheprovider 2>&1 | tail -15 | tee "$out/test_bank_cuda.txt"
timeout 60 python experiments/bench_bank.py --device cuda --iters 10 2>&1 | tee "$out/bench_bank.txt"
fi
