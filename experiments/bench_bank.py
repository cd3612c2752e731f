"""Time one PPO iteration of the arm banks on synthetic data (no simulator), stock rsl-rl vs batched.

Cases: one stock learner on all envs, K stock learners splitting them, and the batched bank with
K = 1 and each ``--arms`` value (envs split evenly), eager and (on CUDA) with CUDA graphs. Goals
(issue 6): batched K=8 at <= 1.25x one stock learner; batched K=1 >= 2x faster than stock.

Usage (repo root): PYTHONPATH=. .venv/bin/python experiments/bench_bank.py [--device cuda] [--num-envs 4096]
CPU smoke run:     PYTHONPATH=. .venv/bin/python experiments/bench_bank.py --device cpu --num-envs 256 --iters 2
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDict

from orso_warp.arms import ArmBank, PPOConfig, StockArmBank
from orso_warp.batched_bank import BatchedArmBank


class SyntheticEnv:
    """Preallocated random observations, rewards and dones, refreshed in place each step."""

    def __init__(self, num_envs: int, obs_dim: int, device: str):
        self.obs = TensorDict({"policy": torch.randn(num_envs, obs_dim, device=device)}, batch_size=[num_envs])
        self.rew = torch.zeros(num_envs, device=device)
        self.dones = torch.zeros(num_envs, dtype=torch.bool, device=device)
        self.time_outs = torch.zeros(num_envs, dtype=torch.bool, device=device)
        self._u = torch.zeros(num_envs, device=device)

    def step(self, actions: torch.Tensor):
        self.obs["policy"].normal_()
        self.rew.copy_(actions[:, 0]).mul_(-0.1).add_(1.0)
        self._u.uniform_()
        torch.lt(self._u, 0.02, out=self.dones)
        torch.lt(self._u, 0.01, out=self.time_outs)
        return self.obs, self.rew, self.dones, {"time_outs": self.time_outs}


def split(num_envs: int, k: int) -> list[slice]:
    n = num_envs // k
    return [slice(i * n, num_envs if i == k - 1 else (i + 1) * n) for i in range(k)]


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def time_bank(bank: ArmBank, env: SyntheticEnv, cfg: PPOConfig, iters: int, warmup: int, device: str) -> dict:
    """Median ms of rollout (steps + returns), update and whole iteration over ``iters`` timed iterations."""
    rollout, update = [], []
    obs = env.obs
    for it in range(warmup + iters):
        sync(device)
        t0 = time.perf_counter()
        with torch.inference_mode():
            for _ in range(cfg.num_steps_per_env):
                actions = bank.act(obs)
                obs, rew, dones, extras = env.step(actions)
                bank.process_env_step(obs, rew, dones, extras)
            bank.compute_returns(obs)
        sync(device)
        t1 = time.perf_counter()
        bank.update()
        sync(device)
        t2 = time.perf_counter()
        if it >= warmup:
            rollout.append(1e3 * (t1 - t0))
            update.append(1e3 * (t2 - t1))
    r, u = statistics.median(rollout), statistics.median(update)
    return {"rollout": r, "update": u, "total": r + u}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--num-envs", type=int, default=4096)
    parser.add_argument("--obs-dim", type=int, default=67)
    parser.add_argument("--num-actions", type=int, default=21)
    parser.add_argument("--arms", type=int, nargs="+", default=[8, 16], help="K values of the batched bank")
    parser.add_argument("--stock-arms", type=int, nargs="*", default=[8], help="K values of split stock learners")
    parser.add_argument("--iters", type=int, default=10, help="timed iterations per case")
    parser.add_argument("--warmup", type=int, default=3, help="untimed iterations (graph capture happens here)")
    parser.add_argument("--graphs", choices=["both", "on", "off"], default="both", help="CUDA graphs (CUDA only)")
    parser.add_argument("--steps", type=int, default=24, help="num_steps_per_env")
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 128, 128])
    args = parser.parse_args()

    dev = args.device
    cfg = PPOConfig(num_steps_per_env=args.steps, hidden_dims=tuple(args.hidden))
    env = SyntheticEnv(args.num_envs, args.obs_dim, dev)
    graph_modes = {"both": [False, True], "on": [True], "off": [False]}[args.graphs]
    if not dev.startswith("cuda"):
        graph_modes = [False]
    samples = args.num_envs * args.steps
    name = torch.cuda.get_device_name() if dev.startswith("cuda") else "cpu"
    print(
        f"device {name}, torch {torch.__version__}, {args.num_envs} envs x {args.steps} steps, obs {args.obs_dim}, "
        f"actions {args.num_actions}, MLP {args.hidden}, {cfg.num_learning_epochs} epochs x {cfg.num_mini_batches} mb"
    )

    cases: list[tuple[str, int, bool]] = [("stock", k, False) for k in [1, *args.stock_arms]]
    cases += [("batched", k, g) for g in graph_modes for k in [1, *args.arms]]
    results = {}
    print(f"{'case':<28}{'rollout ms':>12}{'update ms':>12}{'total ms':>12}{'samples/s':>14}")
    for kind, k, graphs in cases:
        torch.manual_seed(0)
        if kind == "stock":
            bank: ArmBank = StockArmBank(k, env.obs, args.num_actions, cfg, dev)
        else:
            bank = BatchedArmBank(k, env.obs, args.num_actions, cfg, dev, use_cuda_graphs=graphs)
        bank.set_allocation(split(args.num_envs, k))
        res = time_bank(bank, env, cfg, args.iters, args.warmup, dev)
        label = f"{kind} K={k}" + (" graphs" if graphs else (" eager" if kind == "batched" else ""))
        results[label] = res
        print(
            f"{label:<28}{res['rollout']:>12.1f}{res['update']:>12.1f}{res['total']:>12.1f}"
            f"{samples / res['total'] * 1e3:>14,.0f}"
        )
        del bank
        if dev.startswith("cuda"):
            torch.cuda.empty_cache()

    base = results["stock K=1"]["total"]
    print("\nratios (total time per iteration)")
    for label, res in results.items():
        print(f"  {label:<26} {res['total'] / base:6.2f}x one stock learner")
    best = "graphs" if True in graph_modes else "eager"
    one = results.get(f"batched K=1 {best}")
    if one:
        print(f"goal: batched K=1 ({best}) speed-up over stock = {base / one['total']:.2f}x (target >= 2x)")
    eight = results.get(f"batched K=8 {best}")
    if eight:
        print(f"goal: batched K=8 ({best}) cost = {eight['total'] / base:.2f}x one stock learner (target <= 1.25x)")


if __name__ == "__main__":
    main()
