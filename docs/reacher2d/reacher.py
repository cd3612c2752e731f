"""A planar two-link reacher: move the fingertip onto a target that is new every episode.

The complete example of docs/custom-tasks.md (tests/test_custom_task.py imports and trains it).
Task metric: the fraction of an episode's control steps with the fingertip within 2 cm of the target
(0..1). Episodes never fail; they time out after 50 control steps (1 s).
"""

from pathlib import Path

import torch

from orso_warp import Task, register_task

HERE = Path(__file__).parent
NEAR = 0.02  # m: the fingertip counts as on the target within this distance


def setup(env) -> dict[str, torch.Tensor]:
    # Per-world buffers, (N, ...): saved and restored with the simulator state, written in place only.
    return {"target": torch.zeros(env.num_envs, 2, device=env.device)}


def reset(env, mask: torch.Tensor) -> None:
    # Only the worlds in mask (N,) bool: a small random arm pose and a target 5-20 cm from the base.
    n = env.num_envs
    qpos = (env.rand(n, 2) - 0.5) * 0.2
    radius, angle = 0.05 + 0.15 * env.rand(n), 2 * torch.pi * env.rand(n)
    target = torch.stack([radius * torch.cos(angle), radius * torch.sin(angle)], dim=1)
    env.sim.qpos.copy_(torch.where(mask[:, None], qpos, env.sim.qpos))
    env.sim.qvel.masked_fill_(mask[:, None], 0.0)
    env.buffers["target"].copy_(torch.where(mask[:, None], target, env.buffers["target"]))


def fingertip(env) -> torch.Tensor:
    # (N, 2) fingertip position in the plane: a body pose, fresh because the task sets needs_kinematics.
    return env.sim.xpos[:, env.sim.body_id("fingertip"), :2]


def to_target(env) -> torch.Tensor:
    return env.buffers["target"] - fingertip(env)  # (N, 2)


def observations(env) -> torch.Tensor:
    q, v = env.sim.qpos, env.sim.qvel
    return torch.cat([torch.cos(q), torch.sin(q), v, env.buffers["target"], to_target(env)], dim=1)  # (N, 10)


def reward_state(env) -> dict[str, torch.Tensor]:
    d = to_target(env)
    return {"to_target": d, "distance": d.norm(dim=1), "joint_vel": env.sim.qvel,
            "actions": env.actions, "dt": env.dt_tensor}


TASK = register_task(Task(
    name="reacher2d",
    mjcf=HERE / "reacher.xml",
    description="move the fingertip of a planar two-link arm onto the target and keep it there",
    num_obs=10,
    frame_skip=2,
    episode_length=50,
    action_scale=1.0,
    setup=setup,
    reset=reset,
    post_physics=lambda env: None,                              # nothing to update: no task buffer changes per step
    observations=observations,
    terminated=lambda env: torch.zeros(env.num_envs, dtype=torch.bool, device=env.device),   # never fails
    task_metric=lambda env: (to_target(env).norm(dim=1) < NEAR).float(),
    metric_reduction="mean",
    metric_doc="fraction of the episode's control steps with the fingertip within 2 cm of the target",
    reward_state=reward_state,
    reward_state_doc={
        "to_target": "(N, 2) target minus fingertip position in the plane, m",
        "distance": "(N,) fingertip-to-target distance, m (the reach is 0.21 m)",
        "joint_vel": "(N, 2) joint angular velocities, rad/s",
        "actions": "(N, 2) the policy's actions in [-1, 1] (joint torques)",
        "dt": "() control step, s",
    },
    human_reward=HERE / "rewards" / "human.py",
    candidates_dir=HERE / "rewards",
    needs_kinematics=True,                                      # fingertip() reads body poses
    metric_range=(0.0, 1.0),
    default_num_envs=1024,
    n_iters=100,
))
