"""A custom task defined outside the package: balance a pendulum upright.

Loaded by the tests with ``orso_warp.task.load_task_file`` (which registers ``TASK``), exactly as a
user's own task file would be.
"""

from pathlib import Path

import torch

from orso_warp.task import Task

HERE = Path(__file__).parent
MAX_ANGLE = 1.0  # rad from upright: the pendulum counts as fallen beyond this


def setup(env) -> dict[str, torch.Tensor]:
    # A per-world buffer, to exercise get_state/set_state of task buffers: steps spent upright.
    return {"upright_steps": torch.zeros(env.num_envs, dtype=torch.long, device=env.device)}


def reset(env, mask: torch.Tensor) -> None:
    n = env.num_envs
    qpos = (env.rand(n, 1) - 0.5) * 0.4  # +-0.2 rad
    qvel = (env.rand(n, 1) - 0.5) * 0.4  # +-0.2 rad/s
    env.sim.qpos.copy_(torch.where(mask[:, None], qpos, env.sim.qpos))
    env.sim.qvel.copy_(torch.where(mask[:, None], qvel, env.sim.qvel))
    env.buffers["upright_steps"].masked_fill_(mask, 0)


def post_physics(env) -> None:
    env.buffers["upright_steps"] += (env.sim.qpos[:, 0].abs() < 0.2).long()


def observations(env) -> torch.Tensor:
    angle, angvel = env.sim.qpos[:, 0], env.sim.qvel[:, 0]
    return torch.stack([torch.cos(angle), torch.sin(angle), angvel], dim=1)


def terminated(env) -> torch.Tensor:
    return env.sim.qpos[:, 0].abs() > MAX_ANGLE


def task_metric(env) -> torch.Tensor:
    return torch.cos(env.sim.qpos[:, 0])


def reward_state(env) -> dict[str, torch.Tensor]:
    return {
        "angle": env.sim.qpos[:, 0],
        "angvel": env.sim.qvel[:, 0],
        "upright_steps": env.buffers["upright_steps"],
        "actions": env.actions,
        "terminated": env.last_terminated,
        "dt": env.dt_tensor,
    }


TASK = Task(
    name="test_pendulum",
    mjcf=HERE / "pendulum.xml",
    description="keep a pendulum upright",
    num_obs=3,
    frame_skip=2,
    episode_length=50,
    action_scale=1.0,
    setup=setup,
    reset=reset,
    post_physics=post_physics,
    observations=observations,
    terminated=terminated,
    task_metric=task_metric,
    metric_reduction="mean",
    metric_doc="mean cosine of the angle from upright over the episode (1 = always upright)",
    reward_state=reward_state,
    reward_state_doc={
        "angle": "(N,) pendulum angle from upright, rad (the episode fails beyond +-1)",
        "angvel": "(N,) angular velocity, rad/s",
        "upright_steps": "(N,) steps of this episode spent within 0.2 rad of upright",
        "actions": "(N, 1) the policy's action in [-1, 1] (motor torque)",
        "terminated": "(N,) bool, True where the pendulum fell this step",
        "dt": "() control step, s",
    },
    human_reward=HERE / "human.py",
    default_num_envs=16,
)
