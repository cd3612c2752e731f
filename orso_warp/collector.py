"""One PPO iteration's rollout, and the task metric of every arm's finished episodes summed on the device.

The rollout is rsl-rl's: ``num_steps_per_env`` times act -> env.step -> process_env_step under
inference mode, then compute_returns. Each step the finished worlds' episode metrics are added into
per-arm sums with one ``index_add_`` over ``slot_arm``; the sums leave the device once per iteration
(``host_stats``), together with the running episodes' partial metric (the fallback while no episode
has ended).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict

from orso_warp.arms import ArmBank
from orso_warp.env import OrsoEnv


@dataclass
class IterationStats:
    """Per arm (index k) after one iteration: host lists of length num_arms."""

    metric_sum: list[float]
    """Sum of the episode task metrics of the episodes that ended."""
    episodes: list[float]
    """How many episodes ended."""
    length_sum: list[float]
    """Sum of those episodes' lengths (control steps)."""
    partial: list[float]
    """Mean task metric so far of the episodes still running."""


class RolloutCollector:
    """Runs the rollout of every arm with slots and aggregates the task metric per arm."""

    def __init__(self, env: OrsoEnv, num_arms: int, num_steps: int):
        self.env = env
        self.num_arms = num_arms
        self.num_steps = num_steps
        dev = env.device
        # Index num_arms collects the slots no arm owns.
        self._metric_sum = torch.zeros(num_arms + 1, device=dev)
        self._count = torch.zeros(num_arms + 1, device=dev)
        self._len_sum = torch.zeros(num_arms + 1, device=dev)

    def rollout(self, bank: ArmBank, obs: TensorDict, slot_arm: torch.Tensor) -> TensorDict:
        """num_steps env steps of every arm with slots, then their returns; the next observations."""
        env = self.env
        for t in (self._metric_sum, self._count, self._len_sum):
            t.zero_()
        idx = torch.where(slot_arm >= 0, slot_arm, self.num_arms)
        with torch.inference_mode():
            for _ in range(self.num_steps):
                actions = bank.act(obs)
                obs, rew, dones, extras = env.step(actions)
                bank.process_env_step(obs, rew, dones, extras)
                ended = ~torch.isnan(extras["episode_metric"])
                self._metric_sum.index_add_(0, idx, torch.where(ended, extras["episode_metric"], 0.0))
                self._count.index_add_(0, idx, ended.float())
                self._len_sum.index_add_(0, idx, extras["episode_length"].float())
            bank.compute_returns(obs)
        return obs

    def _partial_metric(self, slot_arm: torch.Tensor) -> torch.Tensor:
        """(K+1,) mean task metric of each arm's episodes in progress."""
        env = self.env
        if env.task.metric_reduction == "mean":
            m = env.metric_sum / env.episode_length_buf.clamp(min=1)
        else:
            m = env.metric_sum
        idx = torch.where(slot_arm >= 0, slot_arm, self.num_arms)
        s = torch.zeros(self.num_arms + 1, device=env.device).index_add_(0, idx, m)
        c = torch.zeros(self.num_arms + 1, device=env.device).index_add_(0, idx, torch.ones_like(m))
        return s / c.clamp(min=1)

    def host_stats(self, slot_arm: torch.Tensor) -> IterationStats:
        """The iteration's per-arm sums on the host: one transfer."""
        host = torch.stack([self._metric_sum, self._count, self._len_sum, self._partial_metric(slot_arm)]).tolist()
        return IterationStats(*host)


__all__ = ["IterationStats", "RolloutCollector"]
