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
    torchrun --nproc-per-node 4 experiments/bench_train.py --task ant   # one run over 4 GPUs (--num-envs each)

Under torchrun each rank simulates --num-envs worlds; the table gives env-steps/s of all ranks together
(every rank's env steps over the slowest rank's time) and of each rank.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import torch

from orso_warp import distributed
from orso_warp.arms import PPOConfig
from orso_warp.generate import generate_candidates
from orso_warp.orso import Orso, OrsoConfig
from orso_warp.task import get_task


def sync(run: Orso) -> None:
    if run.device.type == "cuda":
        torch.cuda.synchronize(run.device)


def time_case(cfg: OrsoConfig, steps: int, warmup: int) -> tuple[float, list[float]]:
    """Env-steps/s over ``steps`` timed selection steps (TensorBoard logging off: host-side I/O only): of
    every rank together, and of each rank (one entry without torchrun)."""
    run = Orso(cfg)
    run.log.iteration = lambda *args, **kwargs: None
    for _ in range(warmup):
        run.selection_step()
    sync(run)
    distributed.barrier()
    t0 = time.perf_counter()
    env_steps0 = run.total_env_steps
    for _ in range(steps):
        run.selection_step()
    sync(run)
    seconds = distributed.all_gather_object(time.perf_counter() - t0)
    own_steps = (run.total_env_steps - env_steps0) / run.world_size  # total_env_steps counts every rank's worlds
    run.close()
    return own_steps * run.world_size / max(seconds), [own_steps / s for s in seconds]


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
    world = distributed.env_world_size()
    say = print if os.environ.get("RANK", "0") == "0" else (lambda *a, **k: None)  # rank 0 prints the table
    procs = f"  processes: {world} ({args.num_envs} worlds each)" if world > 1 else ""
    say(f"device: {card}  date: {time.strftime('%Y-%m-%d')}  task: {args.task}  envs: {args.num_envs}{procs}  "
        f"PPO: 24 steps x 5 epochs x 4 minibatches, MLP 256-128-128")
    say("| case | K | env-steps/s | per rank | cost vs one stock learner |")
    say("|---|---|---|---|---|")
    base = None

    def case(name: str, k: int, c: OrsoConfig) -> None:
        """Time one case and print its row at once (a failure is printed, the other cases still run)."""
        nonlocal base
        try:
            rate, per_rank = time_case(c, args.steps, args.warmup)
        except Exception as e:  # noqa: BLE001 - a benchmark reports what broke and goes on
            say(f"| {name} | {k} | failed: {type(e).__name__}: {e} | - | - |", flush=True)
            return
        if base is None and name == "one stock learner":
            base = rate
        ratio = f"{base / rate:.2f}x" if base else "-"
        ranks = ", ".join(f"{r / 1e3:.1f} k" for r in per_rank)
        say(f"| {name} | {k} | {rate / 1e3:.1f} k | {ranks} | {ratio} |", flush=True)

    if "one" in args.cases:
        case("one stock learner", 1, cfg(baseline="human"))
    if "one_batched" in args.cases:
        case("one batched learner", 1, cfg(baseline="human", bank="batched"))
    for k in args.ks:
        split = dict(candidates=subset(k), mode="split", num_blocks=k, selector="round_robin")
        if "single" in args.cases:
            case("ORSO single, stock", k, cfg(candidates=subset(k)))
        if "split" in args.cases:
            case("ORSO split, stock", k, cfg(**split))
        if "split_batched" in args.cases:
            case("ORSO split, batched bank", k, cfg(**split, bank="batched"))


if __name__ == "__main__":
    main()
