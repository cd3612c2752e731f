"""Env-steps/s of the whole ORSO loop (physics + K policies + PPO updates) vs one PPO learner alone.

Same env, same batch, same run: each case builds an ``Orso`` run and times whole selection steps
(one PPO iteration each) after warm-up. Cases:

    one learner     --baseline human, one stock rsl-rl PPO on all slots
    single K        the paper's ORSO: all slots to the chosen arm, stock learners
    split K         K arms on K blocks of the batch, stock learners (launch-bound: ~K x one)
    split K batched the stacked bank (batched_bank.py), CUDA-graphed on GPU
    one batched     the stacked bank with one arm

    python experiments/bench_train.py                        # humanoid, 4096 envs, K = 8 and 16
    python experiments/bench_train.py --task cartpole --num-envs 256 --ks 4 --steps 2   # CPU smoke
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from orso_warp.arms import PPOConfig
from orso_warp.generate import generate_candidates
from orso_warp.orso import Orso, OrsoConfig
from orso_warp.task import get_task


def sync(run: Orso) -> None:
    if run.device.type == "cuda":
        torch.cuda.synchronize(run.device)


def time_case(cfg: OrsoConfig, steps: int, warmup: int) -> float:
    """Env-steps/s over ``steps`` timed selection steps."""
    run = Orso(cfg)
    for _ in range(warmup):
        run._selection_step()
    sync(run)
    t0 = time.perf_counter()
    env_steps0 = run.total_env_steps
    for _ in range(steps):
        run._selection_step()
    sync(run)
    rate = (run.total_env_steps - env_steps0) / (time.perf_counter() - t0)
    run.close()
    return rate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="humanoid")
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--ks", type=int, nargs="+", default=[8, 16])
    p.add_argument("--steps", type=int, default=4, help="timed selection steps (one PPO iteration each)")
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--device", default=None)
    p.add_argument("--cases", nargs="+", default=["one", "one_batched", "single", "split", "split_batched"])
    args = p.parse_args()

    task = get_task(args.task)
    tmp = Path(tempfile.mkdtemp(prefix="orso-bench-"))
    kmax = max(args.ks)
    cand_dir = tmp / "candidates"
    generate_candidates(task, "parametric", kmax, cand_dir, seed=0)
    names = sorted(p.stem for p in cand_dir.glob("*.py"))

    def subset(k: int) -> str:
        d = tmp / f"k{k}"
        if not d.exists():
            d.mkdir()
            for n in names[:k]:
                (d / f"{n}.py").write_text((cand_dir / f"{n}.py").read_text())
        return str(d)

    def cfg(**kw) -> OrsoConfig:
        base = dict(task=args.task, num_envs=args.num_envs, device=args.device, n_iters=100_000, iters_per_step=1,
                    budget=1000.0, progress=False, record_episodes=0, ppo=PPOConfig(),
                    run_dir=str(tmp / f"run-{time.time_ns()}"))
        return OrsoConfig(**(base | kw))

    dev = "cuda" if torch.cuda.is_available() and args.device in (None, "cuda") else (args.device or "cpu")
    card = torch.cuda.get_device_name() if dev.startswith("cuda") else "CPU"
    print(f"device: {card}  date: {time.strftime('%Y-%m-%d')}  task: {args.task}  envs: {args.num_envs}  "
          f"PPO: 24 steps x 5 epochs x 4 minibatches, MLP 256-128-128")
    print("| case | K | env-steps/s | cost vs one stock learner |")
    print("|---|---|---|---|")
    base = None
    rows = []
    if "one" in args.cases:
        base = time_case(cfg(baseline="human"), args.steps, args.warmup)
        rows.append(("one stock learner", 1, base))
    if "one_batched" in args.cases:
        rows.append(("one batched learner", 1, time_case(cfg(baseline="human", bank="batched"), args.steps,
                                                            args.warmup)))
    for k in args.ks:
        if "single" in args.cases:
            rows.append(("ORSO single, stock", k, time_case(cfg(candidates=subset(k)), args.steps, args.warmup)))
        if "split" in args.cases:
            rows.append(("ORSO split, stock", k, time_case(cfg(candidates=subset(k), mode="split", num_blocks=k,
                                                                selector="round_robin"), args.steps, args.warmup)))
        if "split_batched" in args.cases:
            rows.append(("ORSO split, batched bank", k,
                         time_case(cfg(candidates=subset(k), mode="split", num_blocks=k, selector="round_robin",
                                       bank="batched"), args.steps, args.warmup)))
    for name, k, rate in rows:
        ratio = f"{base / rate:.2f}x" if base else "-"
        print(f"| {name} | {k} | {rate / 1e3:.1f} k | {ratio} |", flush=True)


if __name__ == "__main__":
    main()
