"""Torch ops one env step issues, and one PPO iteration of the batched bank, by where they come from
(runs on the CPU backend, no GPU needed).

Eagerly, every non-view op is one kernel launch from Python; on CUDA the env and the bank capture them
into CUDA graphs, where each is still one graph node with its few microseconds of GPU time, however
small: their count, not their arithmetic, sets the learner's cost (docs/benchmarks.md). Warp kernels
(physics, the env's bookkeeping kernels) are not counted.

    python experiments/count_step_ops.py --tasks cartpole ant humanoid
    python experiments/count_step_ops.py --tasks humanoid --learner   # the bank's act and update too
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
    p.add_argument("--learner", action="store_true",
                   help="also count one rollout step (act) and one update of the batched bank, one arm, the task's PPO")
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
        if args.learner:
            count_learner(env)


def count_learner(env) -> None:
    """Torch ops of the batched bank (one arm on every slot): one act, and one PPO update by source."""
    from orso_warp.batched_bank import BatchedArmBank
    from orso_warp.config import OrsoConfig

    ppo = OrsoConfig(task=env.task.name).for_task(env.task).ppo
    obs = env.get_observations()
    bank = BatchedArmBank(1, obs, env.num_actions, ppo, "cpu", use_cuda_graphs=False)
    bank.set_allocation([slice(0, env.num_envs)])
    with OpsBySource() as act_ops:
        with torch.inference_mode():
            actions = bank.act(obs)
    for _ in range(2):  # the second update is the one counted (the first sets up lazy state)
        with torch.inference_mode():
            for step in range(ppo.num_steps_per_env):
                obs, rew, dones, extras = env.step(actions)
                bank.process_env_step(obs, rew, dones, extras)
                if step < ppo.num_steps_per_env - 1:
                    actions = bank.act(obs)
            bank.compute_returns(obs)
        with OpsBySource() as ops:
            bank.update()
        with torch.inference_mode():
            actions = bank.act(obs)
    n_mb = ppo.num_learning_epochs * ppo.num_mini_batches
    total = sum(ops.counts.values())
    print(f"  batched bank, MLP {'-'.join(map(str, ppo.hidden_dims))}: {sum(act_ops.counts.values())} torch ops per act; "
          f"{total} per update = {total / n_mb:.0f} per minibatch ({ppo.num_learning_epochs} epochs x "
          f"{ppo.num_mini_batches} minibatches; backward ops count under StackedPPO.update)")
    for where, k in ops.counts.most_common():
        print(f"  {k:5d}  {where}")


if __name__ == "__main__":
    main()
