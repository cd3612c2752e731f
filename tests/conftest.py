"""Shared helpers for the simulator/env/task tests.

Warp compiles MuJoCo Warp kernels once per process (and caches them in ~/.cache/warp), so envs are
cheap to build after the first one of a model: tests build fresh small envs (4-8 worlds, CPU) rather
than share mutable ones.
"""

from __future__ import annotations

import dataclasses
import itertools

import pytest
import torch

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
