"""Gymnasium entry points: ``gymnasium.make("orso_warp/Humanoid-v0", num_envs=4096)``; a custom task gets
``orso_warp/<CamelCase name>-v0`` when it is registered (``gym_ids.gym_id``).

The env is already vectorised on the device, so, like Isaac Lab and mjlab, it is a ``gym.Env`` with
``is_vector_env = True`` whose spaces are batched. Autoreset mode is SAME_STEP (Isaac Lab / rsl-rl
semantics): a finished world is reset inside ``step``; the returned observation is the new
episode's first one and ``info["final_obs"]`` holds the last observation of the finished episode.
Observations, rewards, terminated and truncated are torch tensors on the env's device. The reward
is the task's human-engineered reward unless ``reward_file`` names another candidate. A ``reward_file``
is validated like a training candidate (sandbox process, at this env's batch size and device) and, as
every reward, runs under its guard: after a failure its reward is 0 and ``info["reward_failure"]``
says why (NaN/Inf is flagged on the device: ``env.reward_guard.failure()``, one sync).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from orso_warp.env import EnvConfig, OrsoEnv, RewardSlot
from orso_warp.gym_ids import SHIPPED_GYM_IDS
from orso_warp.task import get_task

GYM_IDS = {gid: name for name, gid in SHIPPED_GYM_IDS.items()}
"""The shipped tasks' ids (registered when ``orso_warp`` is imported); a task registered with
``register_task`` gets ``gym_ids.gym_id(name)`` too."""


class OrsoGymEnv(gym.Env):
    """A batched ``gym.Env`` over ``OrsoEnv`` (``is_vector_env = True``)."""

    metadata = {"render_modes": [], "autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
    is_vector_env = True

    def __init__(
        self,
        task: str,
        num_envs: int = 64,
        device: str | None = None,
        seed: int = 0,
        reward_file: str | None = None,
        strict_actions: bool = True,
        validate_reward: bool = True,
    ):
        from orso_warp.candidates import GuardedReward, load_candidate_file, validate_candidates

        self.env = OrsoEnv(get_task(task), EnvConfig(num_envs=num_envs, device=device, seed=seed,
                                                     strict_actions=strict_actions, return_final_obs=True))
        self.num_envs = num_envs
        reward = load_candidate_file(reward_file or self.env.task.human_reward)
        if reward_file is not None and validate_reward:  # untrusted until it passes, like any candidate
            with tempfile.TemporaryDirectory(prefix="orso-gym-validate-") as workdir:
                report = validate_candidates({reward.name: reward.code}, self.env.task, Path(workdir),
                                             num_envs=num_envs, device=self.env.device)  # fmt: skip
            if reward.name in report.rejected:
                raise ValueError(f"reward_file {reward_file} rejected: {report.rejected[reward.name]}")
            reward = report.valid[0]
        self.reward_guard = GuardedReward(reward, self.env.device)
        self.env.set_reward_slots([RewardSlot(slice(0, num_envs), self.reward_guard, reward.name)])
        n_obs, n_act = self.env.num_obs, self.env.num_actions
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (n_obs,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (n_act,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (num_envs, n_obs), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (num_envs, n_act), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.generator.manual_seed(seed)
        return self.env.reset_all()["policy"], {}

    def step(self, action):
        action = torch.as_tensor(action, dtype=torch.float32, device=self.env.device)
        obs, rew, dones, extras = self.env.step(action)
        terminated = extras["terminated"] | extras["unstable"]
        truncated = extras["time_outs"]
        info = {
            "final_obs": extras["final_obs"],  # (num_envs, num_obs); meaningful where terminated | truncated
            "episode_metric": extras["episode_metric"].clone(),
            "episode_length": extras["episode_length"],
        }
        if self.reward_guard.error is not None:  # host-side: no sync
            info["reward_failure"] = self.reward_guard.error
        # Copies: the env's buffers are overwritten in place by the next step.
        return obs["policy"].clone(), rew.clone(), terminated, truncated, info

    def close(self):
        self.env.close()
