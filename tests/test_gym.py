"""Gymnasium entry points: batched spaces, torch outputs, SAME_STEP autoreset with info["final_obs"]."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import orso_warp  # noqa: F401  (registers the ids)
from orso_warp.gym_env import GYM_IDS, OrsoGymEnv
from orso_warp.task import shipped_path


def test_ids_are_registered():
    for gym_id in GYM_IDS:
        assert gym_id in gym.registry


def test_cartpole_reset_step_and_same_step_autoreset():
    env = gym.make("orso_warp/Cartpole-v0", num_envs=8, device="cpu")
    inner = env.unwrapped
    assert isinstance(inner, OrsoGymEnv) and inner.is_vector_env
    assert inner.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    assert env.observation_space.shape == (8, 4) and env.action_space.shape == (8, 1)
    assert inner.single_observation_space.shape == (4,) and inner.single_action_space.shape == (1,)
    obs, info = env.reset(seed=3)
    assert obs.shape == (8, 4) and isinstance(obs, torch.Tensor) and info == {}
    obs2, _ = env.reset(seed=3)
    assert torch.equal(obs, obs2)  # the seed fixes the initial-state draw

    action = env.action_space.sample()  # numpy, as a gymnasium user would pass
    obs, rew, terminated, truncated, info = env.step(action)
    assert obs.shape == (8, 4) and rew.shape == (8,) and terminated.shape == (8,) and truncated.shape == (8,)
    assert terminated.dtype == torch.bool and truncated.dtype == torch.bool
    assert torch.isfinite(rew).all()
    assert not (terminated | truncated).any()

    inner.env.sim.qpos[[2, 5], 1] = 0.6  # two poles past the 0.4 rad limit
    obs, rew, terminated, truncated, info = env.step(np.zeros((8, 1), dtype=np.float32))
    done = terminated | truncated
    assert terminated.tolist() == [i in (2, 5) for i in range(8)] and not truncated.any()
    final = info["final_obs"]
    assert final.shape == (8, 4)
    # Finished worlds: the returned obs is the new episode's first, final_obs the last one of the old.
    assert (final[done, 1].abs() > 0.4).all() and (obs[done, 1].abs() <= 0.1).all()
    assert not torch.equal(final[done], obs[done])
    assert torch.equal(final[~done], obs[~done])
    assert (rew[done] == -2.0).all()  # the human reward's failure value
    assert info["episode_length"].tolist() == [2 if d else 0 for d in done.tolist()]
    assert torch.isfinite(info["episode_metric"]).tolist() == done.tolist()
    env.close()


def test_strict_actions_by_default():
    env = gym.make("orso_warp/Cartpole-v0", num_envs=2, device="cpu")
    env.reset()
    with pytest.raises(ValueError, match="non-finite actions"):
        env.step(np.array([[0.0], [np.nan]], dtype=np.float32))
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 1\)"):
        env.step(np.zeros((2, 2), dtype=np.float32))


def test_reward_file_selects_another_candidate():
    env = gym.make("orso_warp/Cartpole-v0", num_envs=4, device="cpu",
                   reward_file=str(shipped_path("rewards", "cartpole", "action_cost_only.py")))
    env.reset(seed=0)
    _, rew, _, _, _ = env.step(np.zeros((4, 1), dtype=np.float32))
    assert (rew == 0).all()  # effort penalty only
    _, rew, _, _, _ = env.step(np.full((4, 1), 0.5, dtype=np.float32))
    assert torch.allclose(rew, torch.full((4,), -0.25))


def test_step_results_are_not_overwritten_by_the_next_step():
    env = gym.make("orso_warp/Cartpole-v0", num_envs=4, device="cpu",
                   reward_file=str(shipped_path("rewards", "cartpole", "action_cost_only.py")))
    env.reset(seed=0)
    _, first, _, _, _ = env.step(np.zeros((4, 1), dtype=np.float32))
    kept = first.clone()
    env.step(np.ones((4, 1), dtype=np.float32))
    assert torch.equal(first, kept)


@pytest.mark.parametrize("gym_id,n_act", [("orso_warp/Ant-v0", 8), ("orso_warp/Humanoid-v0", 17)])
def test_locomotion_ids_construct_and_step(gym_id, n_act):
    env = gym.make(gym_id, num_envs=4, device="cpu")
    n_obs = 14 + 3 * n_act  # height, local velocities, up/heading, target angle, gravity (3), joints, velocities, actions
    assert env.unwrapped.env.task.num_obs == n_obs
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, n_obs) and env.action_space.shape == (4, n_act)
    obs, rew, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape == (4, n_obs) and torch.isfinite(obs).all()
    assert rew.shape == (4,) and torch.isfinite(rew).all()
    assert info["final_obs"].shape == (4, n_obs)
    env.close()
