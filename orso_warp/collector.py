"""One PPO iteration's rollout, and every arm's task metric summed on the device.

The rollout is rsl-rl's: ``num_steps_per_env`` times act -> env.step -> process_env_step under
inference mode, then compute_returns. Each step the env's per-world numbers are added into per-arm
sums with ``index_add_`` over ``slot_arm``: the episode metrics and lengths of the worlds whose
episode ended, and, for a task whose metric is a per-step mean (``metric_reduction="mean"``), the
per-step metric of every stable world-step. Worlds whose simulation diverged are counted per arm and
excluded from every sum. The sums leave the device once per iteration (``start_host_stats``, read by
``host_stats`` after the next rollout is launched), summed over every rank's worlds under torchrun (so every
rank sees the same numbers, ``distributed.py``).

``fused``: with the batched bank, each rollout step is ``OrsoEnv.step_fused``: the bank's policy step
goes into the env's actions graph, and its storage writes and these sums into the after-physics graph,
so on CUDA a step is three graph launches (actions, physics, after-physics) instead of the bank's two
graphs, the env's three and ~20 kernels launched from Python between them (the step's output copies,
the bank's input copies, the sums). The same work in the same order: on the CPU, where nothing is
captured, the two paths give equal numbers (tests/test_fused_rollout.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict

from orso_warp import distributed
from orso_warp.arms import ArmBank
from orso_warp.batched_bank import BatchedArmBank
from orso_warp.env import OrsoEnv, PolicyStep, StepConsumer
from orso_warp.host_copy import HostCopy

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

    def __init__(self, env: OrsoEnv, num_arms: int, num_steps: int, fused: bool = False):
        self.env = env
        self.num_arms = num_arms
        self.num_steps = num_steps
        self.fused = fused
        """Fuse each rollout step of a batched bank into the env step's graphs (``OrsoEnv.step_fused``)."""
        self.per_step_metric = env.task.metric_reduction == "mean"
        # (num_arms + 1, fields): row num_arms collects the slots no arm owns.
        self._sums = torch.zeros(num_arms + 1, len(_FIELDS), device=env.device)
        self._arm_of_slot = torch.zeros(env.num_envs, dtype=torch.long, device=env.device)
        """Each slot's index into the sums (its arm, or num_arms): in place, the address the graphs read."""
        self._fused_bank: BatchedArmBank | None = None
        self._policy_step: PolicyStep | None = None
        self._consume: StepConsumer | None = None
        self._obs_out: TensorDict | None = None
        self._host = HostCopy()

    def rollout(self, bank: ArmBank | BatchedArmBank, obs: TensorDict, slot_arm: torch.Tensor) -> TensorDict:
        """num_steps env steps of every arm with slots, then their returns; the next observations."""
        env = self.env
        self._sums.zero_()
        self._arm_of_slot.copy_(torch.where(slot_arm >= 0, slot_arm, self.num_arms))
        with torch.inference_mode():
            if self.fused and isinstance(bank, BatchedArmBank):
                return self._fused_rollout(bank, obs)
            for _ in range(self.num_steps):
                actions = bank.act(obs)
                obs, rew, dones, extras = env.step(actions)
                bank.process_env_step(obs, rew, dones, extras)
                self._add_step(extras)
            bank.compute_returns(obs)
        return obs

    def _fused_rollout(self, bank: BatchedArmBank, obs: TensorDict) -> TensorDict:
        if self._fused_bank is not bank:  # bound methods are new objects per access: the env keys graphs by id
            self._fused_bank, self._policy_step, self._consume = bank, bank.policy_step, self._store_and_add
            self._obs_out = obs.clone()  # made before any capture: every step graph writes the same tensors
        bank.begin_fused_rollout(obs)
        for _ in range(self.num_steps):
            self.env.step_fused(self._policy_step, self._consume)
        bank.end_fused_rollout()
        return self._obs_out.clone()

    def _store_and_add(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        """The after-physics end of a fused step: the bank's storage writes, this step's sums, and its
        observations where the rollout's caller gets them (each layout's graph has its own outputs)."""
        self._fused_bank.store_step(obs, rewards, dones, extras)  # type: ignore[union-attr]
        self._add_step(extras)
        self._obs_out.update_(obs)

    def _add_step(self, extras: dict) -> None:
        """This step's episode ends, lengths, per-step metrics and diverged worlds into the per-arm sums: the
        fields as the columns of one (N, fields) matrix, one ``index_add_`` (one kernel, not one per field)."""
        ended = ~torch.isnan(extras["episode_metric"])  # NaN: no episode ended (or it diverged)
        unstable = extras["unstable"].float()
        if self.per_step_metric:
            stable = 1.0 - unstable
            per_step = [extras["task_metric"] * stable, stable]
        else:
            per_step = [torch.zeros_like(unstable)] * 2
        fields = torch.stack([
            torch.where(ended, extras["episode_metric"], 0.0), ended.float(),
            torch.where(ended, extras["episode_length"].float(), 0.0), *per_step, unstable], dim=1)
        self._sums.index_add_(0, self._arm_of_slot, fields)

    def start_host_stats(self) -> None:
        """Start the copy of the iteration's per-arm sums (every rank's worlds) that ``host_stats`` reads: enqueued
        before the next rollout zeroes them, read after it is launched (``host_copy.py``)."""
        self._host.start(distributed.all_reduce_sum_(self._sums)[: self.num_arms])

    def host_stats(self) -> list[ArmIteration]:
        """The iteration's per-arm sums over every rank's worlds, on the host: one transfer."""
        if not self._host.pending:
            self.start_host_stats()
        return [ArmIteration(*row) for row in self._host.get().tolist()]


__all__ = ["ArmIteration", "RolloutCollector"]
