"""One PPO iteration's rollout, and every arm's task metric summed on the device.

The rollout is rsl-rl's: ``num_steps_per_env`` times act -> env.step -> process_env_step under
inference mode, then compute_returns. Each step the env's per-world numbers are added into per-arm
sums with ``index_add_`` over ``slot_arm``: the episode metrics and lengths of the worlds whose
episode ended, and, for a task whose metric is a per-step mean (``metric_reduction="mean"``), the
per-step metric of every stable world-step. Worlds whose simulation diverged are counted per arm and
excluded from every sum. The sums leave the device once per iteration (``host_stats``), summed over
every rank's worlds under torchrun (so every rank sees the same numbers, ``distributed.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict

from orso_warp import distributed
from orso_warp.arms import ArmBank
from orso_warp.env import OrsoEnv

_FIELDS = ("metric_sum", "episodes", "length_sum", "step_metric_sum", "steps", "unstable")


@dataclass
class ArmIteration:
    """One arm's numbers after one PPO iteration (host floats)."""

    metric_sum: float
    """Sum of the episode task metrics of the episodes that ended."""
    episodes: float
    """How many episodes ended (diverged worlds are not episodes)."""
    length_sum: float
    """Sum of those episodes' lengths (control steps)."""
    step_metric_sum: float
    """Sum of the per-step task metric over every stable world-step (mean-reduction tasks; else 0)."""
    steps: float
    """Stable world-steps (mean-reduction tasks; else 0)."""
    unstable: float
    """World resets because the simulation diverged or overflowed."""


class RolloutCollector:
    """Runs the rollout of every arm with slots and aggregates the task metric per arm."""

    def __init__(self, env: OrsoEnv, num_arms: int, num_steps: int):
        self.env = env
        self.num_arms = num_arms
        self.num_steps = num_steps
        self.per_step_metric = env.task.metric_reduction == "mean"
        # (fields, num_arms + 1): index num_arms collects the slots no arm owns.
        self._sums = torch.zeros(len(_FIELDS), num_arms + 1, device=env.device)

    def rollout(self, bank: ArmBank, obs: TensorDict, slot_arm: torch.Tensor) -> TensorDict:
        """num_steps env steps of every arm with slots, then their returns; the next observations."""
        env, sums = self.env, self._sums
        sums.zero_()
        idx = torch.where(slot_arm >= 0, slot_arm, self.num_arms)
        with torch.inference_mode():
            for _ in range(self.num_steps):
                actions = bank.act(obs)
                obs, rew, dones, extras = env.step(actions)
                bank.process_env_step(obs, rew, dones, extras)
                ended = ~torch.isnan(extras["episode_metric"])  # NaN: no episode ended (or it diverged)
                unstable = extras["unstable"].float()
                sums[0].index_add_(0, idx, torch.where(ended, extras["episode_metric"], 0.0))
                sums[1].index_add_(0, idx, ended.float())
                sums[2].index_add_(0, idx, torch.where(ended, extras["episode_length"].float(), 0.0))
                if self.per_step_metric:
                    stable = 1.0 - unstable
                    sums[3].index_add_(0, idx, extras["task_metric"] * stable)
                    sums[4].index_add_(0, idx, stable)
                sums[5].index_add_(0, idx, unstable)
            bank.compute_returns(obs)
        return obs

    def host_stats(self) -> list[ArmIteration]:
        """The iteration's per-arm sums over every rank's worlds, on the host: one transfer."""
        host = distributed.all_reduce_sum_(self._sums)[:, : self.num_arms].t().tolist()
        return [ArmIteration(*row) for row in host]


__all__ = ["ArmIteration", "RolloutCollector"]
