"""A task defined in a file outside the package (tests/custom_task/), registered and used end to end."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import orso_warp
from orso_warp.candidates import load_candidate_file
from orso_warp.env import RewardSlot
from orso_warp.task import get_task, load_task_file

TASK_FILE = Path(__file__).parent / "custom_task" / "task.py"
GYM_ID = "orso_warp_tests/Pendulum-v0"


@pytest.fixture(scope="module")
def task():
    return load_task_file(TASK_FILE)


def test_task_file_registers_its_task(task):
    assert task.name == "test_pendulum"
    assert get_task("test_pendulum") is task
    assert get_task(str(TASK_FILE)).name == "test_pendulum"  # a .py path works as a task name too
    assert task.mjcf.is_file() and task.human_reward.is_file()
    assert "task_metric" in task.reward_state_doc  # added by Task for every task


def test_task_file_without_task_is_refused(tmp_path):
    bad = tmp_path / "not_a_task.py"
    bad.write_text("X = 1\n")
    with pytest.raises(ValueError, match="does not define a module-level TASK"):
        load_task_file(bad)


def test_custom_task_end_to_end(task):
    env = orso_warp.make_env("test_pendulum", num_envs=6, device="cpu", seed=0)
    assert env.num_actions == 1 and env.dt == pytest.approx(0.02)
    human = load_candidate_file(task.human_reward)
    env.set_reward_slots([RewardSlot(slice(0, 6), human.fn, human.name)])
    obs = env.get_observations()["policy"]
    assert obs.shape == (6, 3) and torch.allclose(obs[:, 0] ** 2 + obs[:, 1] ** 2, torch.ones(6))
    assert (env.sim.qpos.abs() <= 0.2).all()
    gen = torch.Generator().manual_seed(0)
    for _ in range(10):
        obs, rew, dones, extras = env.step(torch.rand(6, 1, generator=gen) * 0.2 - 0.1)
        assert obs["policy"].shape == (6, 3) and torch.isfinite(obs["policy"]).all()
        assert torch.isfinite(rew).all() and not dones.any()
    state = env.reward_state
    assert set(state) == set(task.reward_state_doc)
    assert (rew > 0.5).all()  # near upright: cos(angle) minus small costs
    # The motor acts: a full push accelerates the pendulum compared with none.
    a, b = env.get_state(), env.generator.get_state()
    env.step(torch.zeros(6, 1))
    still = env.sim.qvel.clone()
    env.set_state(a)
    env.generator.set_state(b)
    env.step(torch.ones(6, 1))
    assert (env.sim.qvel > still).all()
    # Termination: beyond 1 rad the pendulum has fallen; the human reward gives -1 there.
    env.sim.qpos[3, 0] = 1.5
    _, rew, dones, extras = env.step(torch.zeros(6, 1))
    assert extras["terminated"].tolist() == [i == 3 for i in range(6)] and rew[3] == -1.0
    assert torch.isfinite(extras["episode_metric"]).tolist() == dones.tolist()
    metric = float(extras["episode_metric"][3])
    assert 0.0 < metric < 1.0  # mean cos(angle): about 1 while upright, cos(~1.5) on the last step
    assert env.buffers["upright_steps"][3] == 0 and (env.buffers["upright_steps"][torch.arange(6) != 3] > 0).all()


def test_custom_task_time_out(task):
    env = orso_warp.make_env("test_pendulum", num_envs=2, device="cpu")
    for step in range(1, task.episode_length + 1):
        env.sim.qpos.zero_()  # hold it upright
        env.sim.qvel.zero_()
        _, _, dones, extras = env.step(torch.zeros(2, 1))
        assert dones.all() == (step == task.episode_length)
    assert extras["time_outs"].all() and not extras["terminated"].any()
    assert extras["episode_metric"].tolist() == pytest.approx([1.0, 1.0], abs=1e-4)


def test_custom_task_through_gymnasium(task):
    if GYM_ID not in gym.registry:
        gym.register(id=GYM_ID, entry_point="orso_warp.gym_env:OrsoGymEnv", kwargs={"task": "test_pendulum"},
                     disable_env_checker=True)
    env = gym.make(GYM_ID, num_envs=4, device="cpu")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 3) and env.action_space.shape == (4, 1)
    obs, rew, terminated, truncated, info = env.step(np.zeros((4, 1), dtype=np.float32))
    assert obs.shape == (4, 3) and rew.shape == (4,) and torch.isfinite(rew).all()
    assert not (terminated | truncated).any()
    env.close()
