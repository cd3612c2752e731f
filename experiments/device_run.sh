#!/usr/bin/env bash
# The GPU benchmark session (see docs/benchmarks.md): run from the repo root on the device machine,
# after `source /root/orso-stash/setup.sh`. Each part is time-boxed so partial results come back.
# Usage: bash experiments/device_run.sh OUT_DIR [sim|bank|train|all]
set -u
out=${1:?out dir}; what=${2:-all}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$out/card.txt"
if [ "$what" = sim ] || [ "$what" = all ]; then
  timeout 300 python experiments/bench_sim.py --steps 200 2>&1 | tee "$out/bench_sim.txt"
fi
if [ "$what" = bank ] || [ "$what" = all ]; then
  timeout 150 python -m pytest -q -x tests/test_batched_bank.py -p no:cacheprovider 2>&1 | tail -15 | tee "$out/test_bank_cuda.txt"
  timeout 150 python experiments/bench_bank.py --device cuda 2>&1 | tee "$out/bench_bank.txt"
fi
if [ "$what" = train ] || [ "$what" = all ]; then
  timeout 400 python experiments/bench_train.py 2>&1 | tee "$out/bench_train.txt"
fi
