"""Shared helpers for the simulator/env/task tests.

Warp compiles MuJoCo Warp kernels once per process (and caches them in ~/.cache/warp), so envs are
cheap to build after the first one of a model: tests build fresh small envs (4-8 worlds, CPU) rather
than share mutable ones.
"""

from __future__ import annotations

import dataclasses
import itertools
import traceback

import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

import orso_warp  # noqa: F401  (quiet Warp logging, gymnasium ids)
from orso_warp.env import OrsoEnv, RewardSlot, make_env
from orso_warp.task import Task, get_task, register_task

_counter = itertools.count()


@pytest.fixture
def variant():
    """``variant("cartpole", episode_length=5)``: a registered copy of a task with some fields replaced."""

    def make(base: str, **changes) -> Task:
        task = get_task(base)
        name = f"{base}_test{next(_counter)}"
        return register_task(dataclasses.replace(task, name=name, **changes))

    return make


@pytest.fixture
def env_factory():
    """``env_factory("ant", num_envs=4, reward="human")``: a small CPU env, optionally with the human reward."""

    def make(task: str | Task, num_envs: int = 4, seed: int = 0, reward: str | None = None, **kwargs) -> OrsoEnv:
        env = make_env(task, num_envs=num_envs, device="cpu", seed=seed, **kwargs)
        if reward == "human":
            from orso_warp.candidates import load_candidate_file

            cand = load_candidate_file(env.task.human_reward)
            env.set_reward_slots([RewardSlot(slice(0, num_envs), cand.fn, cand.name)])
        return env

    return make


def zeros_action(env: OrsoEnv) -> torch.Tensor:
    return torch.zeros(env.num_envs, env.num_actions)


class HostRoundTrips(TorchDispatchMode):
    """Records the torch ops that, on a GPU, make the host wait for the device or copy data to it.

    ``aten.lift_fresh`` is ``torch.tensor(python_data)`` (then copied to the device: a blocking
    copy); ``_local_scalar_dense`` / ``is_nonzero`` / ``nonzero`` are ``.item()``, ``bool(t)``,
    ``if t.any():`` and boolean-mask indexing. On the CPU backend these ops are recorded just the
    same, so a CPU test catches a host sync that would stall the GPU's hot loop.
    """

    KINDS = ("aten.lift_fresh", "aten._local_scalar_dense", "aten.is_nonzero", "aten.nonzero")

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[str] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if str(func).startswith(self.KINDS):
            where = [f for f in traceback.extract_stack()[:-1] if "site-packages" not in f.filename]
            self.seen.append(f"{func} at {where[-1].filename}:{where[-1].lineno}" if where else str(func))
        return func(*args, **(kwargs or {}))
