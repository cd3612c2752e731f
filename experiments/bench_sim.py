"""Env loop vs MuJoCo Warp physics alone, per task and batch size, measured in the same run.

physics-only: frame_skip x mjw.step captured in one CUDA graph and replayed (as mujoco_warp's
testspeed does), random fixed controls. env loop: OrsoEnv.step with uniform random actions, i.e.
physics + observations + task metric + human reward + termination + masked auto-reset, with
``capture_env_step=True`` (on CUDA the torch work is captured as CUDA graphs around the physics graph).
"eager torch" is the same loop with ``capture_env_step=False`` (physics graph only), for comparison.
All are reported in world-steps/s (env-steps/s x frame_skip); the ratio is env loop / physics only.
"host ms" is the time Python took to issue one env step (before the final synchronize): when it is
close to the step's wall time (1000 x worlds x frame_skip / rate), the loop is host-bound.

    python experiments/bench_sim.py                     # cartpole, ant, humanoid at 1024/4096/8192
    python experiments/bench_sim.py --tasks humanoid --worlds 4096 --steps 200
"""

from __future__ import annotations

import argparse
import time

import torch
import warp as wp

from orso_warp.candidates import load_candidate_file
from orso_warp.env import EnvConfig, OrsoEnv, RewardSlot
from orso_warp.sim import BatchedSim, load_mjcf
from orso_warp.task import get_task


def _sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def physics_only(task, n: int, steps: int, warmup: int, device: str | None) -> float:
    sim = BatchedSim(load_mjcf(task.mjcf, task.physics), n, device, frame_skip=task.frame_skip,
                     nconmax=task.nconmax, njmax=task.njmax)
    sim.ctrl.copy_((torch.rand_like(sim.ctrl) * 2 - 1) * 0.5)
    for _ in range(warmup):
        sim.step()
    _sync(sim.device)
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    _sync(sim.device)
    return n * steps * task.frame_skip / (time.perf_counter() - t0)


def env_loop(task, n: int, steps: int, warmup: int, device: str | None, capture: bool = True) -> tuple[float, float, int]:
    """World-steps/s, host ms per step, unstable worlds."""
    env = OrsoEnv(task, EnvConfig(num_envs=n, device=device, capture_env_step=capture))
    human = load_candidate_file(task.human_reward)
    env.set_reward_slots([RewardSlot(slice(0, n), human.fn, "human")])
    dt, host = timed_steps(env, steps, warmup)
    return n * steps * task.frame_skip / dt, 1e3 * host / steps, int(env.unstable_count)


def timed_steps(env: OrsoEnv, steps: int, warmup: int) -> tuple[float, float]:
    """(wall s, host s) of ``steps`` env steps with uniform random actions, after ``warmup`` steps."""
    actions = torch.empty(env.num_envs, env.num_actions, device=env.device)
    for _ in range(warmup):
        env.step(actions.uniform_(-1, 1))
    _sync(env.device)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(actions.uniform_(-1, 1))
    host = time.perf_counter() - t0
    _sync(env.device)
    return time.perf_counter() - t0, host


def main() -> None:
    # argparse, not tyro: this script also runs on the bare GPU image (torch + the simulator only).
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=["cartpole", "ant", "humanoid"])
    p.add_argument("--worlds", type=int, nargs="+", default=[1024, 4096, 8192])
    p.add_argument("--steps", type=int, default=200, help="control steps timed per measurement")
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--device", default=None)
    args = p.parse_args()
    dev = "cuda" if args.device is None and wp.get_cuda_device_count() > 0 else (args.device or "cpu")
    name = torch.cuda.get_device_name() if dev.startswith("cuda") else "CPU"
    print(f"device: {name}  date: {time.strftime('%Y-%m-%d')}  steps: {args.steps}")
    print("| task | worlds | frame_skip | physics only | env loop | ratio | host ms | env loop, eager torch | ratio "
          "| host ms | unstable |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for tname in args.tasks:
        task = get_task(tname)
        for n in args.worlds:
            phys = physics_only(task, n, args.steps, args.warmup, dev)
            envr, host, unstable = env_loop(task, n, args.steps, args.warmup, dev)
            eager, eager_host, _ = env_loop(task, n, args.steps, args.warmup, dev, capture=False)
            print(f"| {tname} | {n} | {task.frame_skip} | {phys / 1e6:.3f} M | {envr / 1e6:.3f} M | "
                  f"**{envr / phys:.2f}** | {host:.2f} | {eager / 1e6:.3f} M | {eager / phys:.2f} | {eager_host:.2f} "
                  f"| {unstable} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
