"""Env-steps/s of the whole ORSO loop (physics + K policies + PPO updates) against the env loop alone.

Same env, same card, same run: for each batch size the env loop alone is timed first (``OrsoEnv.step``
with uniform random actions, no learner, as ``bench_sim.py``), then each case builds an ``Orso`` run
and times whole selection steps (``--iters-per-step`` PPO iterations each) after warm-up. Issue 18's goals are the
``vs env loop`` column: one arm >= 0.85, ORSO split K = 8 and 16 >= 0.8. Cases:

    one stock       --baseline human, one stock rsl-rl PPO on all slots (the reference learner)
    one             --baseline human, the batched bank (the default) with one arm
    single K        the paper's ORSO: all slots to one arm per step, K arms in the bank
    split K         K arms on K blocks of the batch

    python experiments/bench_train.py                      # humanoid, 4096 and 8192 worlds, K = 1, 8, 16
    python experiments/bench_train.py --precisions fp32 tf32 --worlds 4096
    python experiments/bench_train.py --worlds 4096 --ks 1 8 --blocks-per-arm 4 16 32 --no-stock   # block shapes
    python experiments/bench_train.py --worlds 4096 --ks 1 8 --compile off on --no-stock   # torch.compile
    python experiments/bench_train.py --worlds 4096 --ks 1 8 --fused off on --no-stock   # fused rollout steps
    python experiments/bench_train.py --worlds 4096 --ks 8 16 --modes split --reward-compile   # compiled rewards
    python experiments/bench_train.py --task cartpole --worlds 256 --ks 1 4 --steps 2   # CPU smoke
    python experiments/bench_train.py --worlds 4096 --ks 1 8 --iters-per-step 0   # N as a training runs (n_iters // 100)
    torchrun --nproc-per-node 4 experiments/bench_train.py --task ant   # one run over 4 GPUs (--worlds each)

Split mode computes K candidate rewards every step where the reference computes one (the human reward), so
each K also gets a row of the env loop alone with its K rewards (split's slots, no learner): the part of
split's gap that is the rewards', not the learners'.
Single mode times the round-robin selector after every arm has had a step, so each arm's captured env
step exists (a long run captures each once); the selector's choice does not change an iteration's cost.
The physics cost depends on the actions (a falling humanoid has more contacts than one standing): the env
loop alone is timed under uniform random actions, as the reference figures in docs/benchmarks.md are, and each
whole-loop case also against the env alone replaying one of its own rollouts from the same start state
(``env_reference.py``, the column "vs env alone on the loop's actions"): the learner's share alone.
Under torchrun each rank simulates --worlds worlds; rates are of all ranks together (every rank's env
steps over the slowest rank's time), and of each rank.
"""

from __future__ import annotations

import argparse
import gc
import itertools
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch
from env_reference import record_rollout, time_replay  # experiments/ (this script's folder)

from orso_warp import distributed, slot_storage
from orso_warp.arms import PPOConfig
from orso_warp.generate import generate_candidates
from orso_warp.orso import Orso, OrsoConfig
from orso_warp.task import get_task

ENV_ALONE = "env loop alone"


def sync(run: Orso) -> None:
    if run.device.type == "cuda":
        torch.cuda.synchronize(run.device)


def timed(run: Orso, fn, steps: int, warmup: int) -> tuple[float, list[float]]:
    """Env-steps/s over ``steps`` calls of ``fn`` after ``warmup``: of every rank together, and of each rank."""
    for _ in range(warmup):
        fn()
    sync(run)
    distributed.barrier()
    t0 = time.perf_counter()
    env_steps0 = run.total_env_steps
    for _ in range(steps):
        fn()
    sync(run)
    seconds = distributed.all_gather_object(time.perf_counter() - t0)
    own_steps = (run.total_env_steps - env_steps0) / run.world_size  # total_env_steps counts every rank's worlds
    return own_steps * run.world_size / max(seconds), [own_steps / s for s in seconds]


def env_loop_alone(run: Orso) -> Callable[[], None]:
    """One "iteration" of the env alone on the run's env: num_steps_per_env steps of uniform random actions."""
    run.selection_step()  # the run's slot allocation and reward slots, as the loop steps the env
    env, T = run.env, run.cfg.ppo.num_steps_per_env
    actions = torch.empty(env.num_envs, env.num_actions, device=run.device)

    def iteration() -> None:
        with torch.inference_mode():
            for _ in range(T):
                env.step(actions.uniform_(-1.0, 1.0))
        run.total_env_steps += env.num_envs * T * run.world_size

    return iteration


def time_case(cfg: OrsoConfig, steps: int, warmup: int, env_alone: bool = False
              ) -> tuple[float, list[float], float | None]:
    """Env-steps/s of ``steps`` selection steps of the whole loop, or with ``env_alone`` of the env loop alone
    on the same run's env (TensorBoard logging off: host-side I/O only); for the whole loop (unfused) also the
    env alone replaying one of the loop's own rollouts (``env_reference.py``), every rank's worlds together."""
    run = Orso(cfg)
    run.log.iteration = lambda *args, **kwargs: None
    try:
        rate = timed(run, env_loop_alone(run) if env_alone else run.selection_step, steps, warmup)
        replay = None
        if not env_alone and not cfg.fused_rollout:
            replay = sum(distributed.all_gather_object(time_replay(run, record_rollout(run), steps)))
        errors = run.bank.compile_errors() if cfg.learner_compile else {}
        if errors:  # a compiled case that ran eagerly would time the eager learner under the compiled label
            raise RuntimeError(f"torch.compile fell back to eager: {errors}")
        notes = {g.name: g.compile_note for g in run.arms.guards if cfg.reward_compile and g.compile_note}
        if notes:  # and a case with reward_compile whose rewards ran eagerly
            raise RuntimeError(f"a reward ran eagerly: {notes}")
        errors = run.env.step_capture_errors()
        if errors:  # so would a case whose env step (fused or not) could not be captured
            raise RuntimeError(f"an env step graph fell back to eager: {errors}")
        return (*rate, replay)
    finally:
        run.close()
        gc.collect()  # this case's graphs freed now, not by a collection during the next case's captures


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="humanoid")
    p.add_argument("--worlds", type=int, nargs="+", default=[4096, 8192], help="worlds (per rank under torchrun)")
    p.add_argument("--ks", type=int, nargs="+", default=[1, 8, 16], help="arms; K = 1 is the one-learner case")
    p.add_argument("--modes", nargs="+", default=["single", "split"], choices=("single", "split"))
    p.add_argument("--precisions", nargs="+", default=None, choices=("fp32", "tf32", "bf16"),
                   help="learner precision of the batched cases (OrsoConfig.learner_precision; default: the "
                        "library's for the device, bf16 on CUDA)")
    p.add_argument("--blocks-per-arm", type=int, nargs="+", default=[slot_storage.BLOCKS_PER_ARM],
                   help="the batched bank's blocks per arm (its matmuls' shapes: rows per block ~ N / (blocks x K))")
    p.add_argument("--compile", nargs="+", default=None, choices=("off", "on", "autotune"),
                   help="OrsoConfig.learner_compile of the batched cases (on: torch.compile'd policy step and "
                        "minibatch; autotune: with learner_compile_mode='max-autotune'; default: the library's "
                        "for the device, on for CUDA)")
    p.add_argument("--fused", nargs="+", default=["off"], choices=("off", "on"),
                   help="OrsoConfig.fused_rollout of the batched cases (on: the bank's rollout inside the env step's graphs)")
    p.add_argument("--reward-compile", action=argparse.BooleanOptionalAction, default=None,
                   help="OrsoConfig.reward_compile in every case, the env-alone references included (each reward "
                        "and the guard's checks as one compiled graph; default: the library's for the device, on "
                        "for CUDA)")
    p.add_argument("--no-stock", action="store_true", help="skip the one-stock-learner reference case")
    p.add_argument("--steps", type=int, default=4, help="timed selection steps")
    p.add_argument("--iters-per-step", type=int, default=1,
                   help="PPO iterations per selection step (N). 1: every iteration pays a selection step's "
                        "bookkeeping and, in single mode, the reset of every world that changes arm; 0: the "
                        "task's default, n_iters // 100, as a training runs")
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--device", default=None)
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

    def cfg(worlds: int, **kw) -> OrsoConfig:
        base = dict(task=args.task, num_envs=worlds, device=args.device, n_iters=100_000, iters_per_step=n_per_step,
                    budget=1000.0, progress=False, record_episodes=0, ppo=PPOConfig(), reward_compile=args.reward_compile,
                    run_dir=str(tmp / f"run-{time.time_ns()}"))
        return OrsoConfig(**(base | kw))

    task_cfg = OrsoConfig(task=args.task).for_task(task)
    ppo = task_cfg.ppo  # the task's own PPO settings, as every case runs
    n_per_step = args.iters_per_step or task_cfg.steps_per_selection
    dev = "cuda" if torch.cuda.is_available() and args.device in (None, "cuda") else (args.device or "cpu")
    defaults = OrsoConfig(task=args.task).for_device(dev)  # what a training on this device runs unless told
    args.precisions = args.precisions or [defaults.learner_precision]
    args.compile = args.compile or ["on" if defaults.learner_compile else "off"]
    args.reward_compile = defaults.reward_compile if args.reward_compile is None else args.reward_compile
    card = torch.cuda.get_device_name() if dev.startswith("cuda") else "CPU"
    world = distributed.env_world_size()
    say = print if os.environ.get("RANK", "0") == "0" else (lambda *a, **k: None)  # rank 0 prints the table
    procs = f"  processes: {world} (--worlds each)" if world > 1 else ""
    mlp = "-".join(map(str, ppo.hidden_dims))
    say(f"device: {card}  date: {time.strftime('%Y-%m-%d')}  task: {args.task}{procs}  PPO: {ppo.num_steps_per_env} "
        f"steps x {ppo.num_learning_epochs} epochs x {ppo.num_mini_batches} minibatches, MLP {mlp}; "
        f"{args.steps} timed selection steps of {n_per_step} iteration(s) per case"
        + ("; compiled rewards (reward_compile) in every case" if args.reward_compile else ""))
    say("| case | K | worlds | learner | env-steps/s | vs env loop alone | vs env alone on the loop's actions | per rank |")
    say("|---|---|---|---|---|---|---|---|")

    t_start = time.perf_counter()
    for worlds in args.worlds:
        alone = None

        def case(name: str, k: int, learner: str, c: OrsoConfig, warmup: int, worlds: int = worlds) -> None:
            """Time one case and print its row at once (a failure is printed, the other cases still run)."""
            nonlocal alone
            env_alone = name.startswith(ENV_ALONE)
            try:
                rate, per_rank, replay = time_case(c, args.steps, warmup, env_alone)
            except Exception as e:  # noqa: BLE001 - a benchmark reports what broke and goes on
                say(f"| {name} | {k} | {worlds} | {learner} | failed: {type(e).__name__}: {e} | - | - | - |",
                    flush=True)
                return
            if name == ENV_ALONE:
                alone = rate
            ratio = f"**{rate / alone:.2f}**" if alone and name != ENV_ALONE else "-"
            own = f"**{rate / replay:.2f}** (env {replay / 1e3:.1f} k)" if replay else "-"
            ranks = ", ".join(f"{r / 1e3:.1f} k" for r in per_rank)
            say(f"| {name} | {k} | {worlds} | {learner} | {rate / 1e3:.1f} k | {ratio} | {own} | {ranks} |", flush=True)

        case(ENV_ALONE, 0, "-", cfg(worlds, baseline="human"), args.warmup)

        def split(k: int) -> dict:
            return dict(candidates=subset(k), mode="split", num_blocks=k, selector="round_robin")

        if "split" in args.modes:  # the env with split's K rewards, no learner
            for k in (k for k in args.ks if k > 1):
                case(f"{ENV_ALONE}, {k} rewards", k, "-", cfg(worlds, **split(k)), args.warmup)
        if not args.no_stock:
            case("one learner", 1, "stock fp32", cfg(worlds, baseline="human", bank="stock", learner_precision="fp32"),
                 args.warmup)
        for k, precision, blocks, comp, fused in itertools.product(args.ks, args.precisions, args.blocks_per_arm,
                                                                   args.compile, args.fused):
            slot_storage.BLOCKS_PER_ARM = blocks  # read when each case builds its bank
            learner = (f"batched {precision}" + (f", {blocks} blocks/arm" if len(args.blocks_per_arm) > 1 else "")
                       + {"off": "", "on": ", compiled", "autotune": ", compiled max-autotune"}[comp]
                       + (", fused rollout" if fused == "on" else ""))
            learner_kw = dict(learner_precision=precision, learner_compile=comp != "off", fused_rollout=fused == "on",
                              learner_compile_mode="max-autotune" if comp == "autotune" else "default")
            if k == 1:
                case("one learner", 1, learner, cfg(worlds, baseline="human", **learner_kw), args.warmup)
                continue
            if "single" in args.modes:  # every arm's first step (its env-step capture) in the warm-up
                case("ORSO single", k, learner,
                     cfg(worlds, candidates=subset(k), selector="round_robin", **learner_kw), args.warmup + k)
            if "split" in args.modes:
                case("ORSO split", k, learner, cfg(worlds, **split(k), **learner_kw), args.warmup)
    say(f"(all cases: {time.perf_counter() - t_start:.0f} s)")


if __name__ == "__main__":
    main()
