"""Torch ops one env step issues, by where they come from (runs on the CPU backend, no GPU needed).

Eagerly, every non-view op is one kernel launch from Python; on CUDA the env captures them into
CUDA graphs, where each is still one graph node (GPU time). Warp kernels (physics, the env's
bookkeeping kernels) are not counted.

    python experiments/count_step_ops.py --tasks cartpole ant humanoid
"""

from __future__ import annotations

import argparse
import collections
import traceback
from pathlib import Path

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from orso_warp.candidates import load_candidate_file
from orso_warp.env import RewardSlot, make_env

VIEWS = ("view", "slice", "select", "expand", "unsqueeze", "squeeze", "alias", "detach", "t.default", "unbind",
         "split", "as_strided", "empty")  # fmt: skip
"""Ops that launch no kernel (views, allocations)."""


class OpsBySource(TorchDispatchMode):
    def __init__(self) -> None:
        super().__init__()
        self.counts: collections.Counter[str] = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if not any(v in str(func) for v in VIEWS):
            ours = [f for f in traceback.extract_stack()[:-1] if "site-packages" not in f.filename]
            f = ours[-1]
            self.counts[f"{Path(f.filename).name}:{f.name}"] += 1
        return func(*args, **(kwargs or {}))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=["cartpole", "ant", "humanoid"])
    p.add_argument("--num-envs", type=int, default=16)
    args = p.parse_args()
    for name in args.tasks:
        env = make_env(name, num_envs=args.num_envs, device="cpu")
        human = load_candidate_file(env.task.human_reward)
        env.set_reward_slots([RewardSlot(slice(0, env.num_envs), human.fn, "human")])
        actions = torch.zeros(env.num_envs, env.num_actions)
        env.step(actions)
        with OpsBySource() as ops:
            env.step(actions)
        print(f"{name}: {sum(ops.counts.values())} torch ops per env step (human reward)")
        for where, k in ops.counts.most_common():
            print(f"  {k:4d}  {where}")


if __name__ == "__main__":
    main()
