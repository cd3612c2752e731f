"""Cart-pole balance: push the cart so the pole stays upright.

Task metric: control steps the pole is kept upright per episode (max 500; one step = 0.02 s), the
episode length at reset that Eureka/ORSO use for Isaac Gym's cartpole.
Episodes end when the pole tips past 0.4 rad or the cart leaves the rail (terminated), or after
500 steps = 10 s (time-out).
"""

from pathlib import Path

import torch

from orso_warp.task import PhysicsOptions, Task, shipped_path

HERE = Path(__file__).parent
MAX_ANGLE = 0.4  # rad; past this the pole counts as fallen
MAX_CART = 1.8  # m; the rail's joint limit is 2.0


def setup(env) -> dict[str, torch.Tensor]:
    return {}


def reset(env, mask: torch.Tensor) -> None:
    # Small random tilt and push, like Isaac Gym's cartpole: uniform in +-0.1 (pos) and +-0.25 (vel).
    n = env.num_envs
    qpos = (env.rand(n, 2) - 0.5) * 0.2
    qvel = (env.rand(n, 2) - 0.5) * 0.5
    env.sim.qpos.copy_(torch.where(mask[:, None], qpos, env.sim.qpos))
    env.sim.qvel.copy_(torch.where(mask[:, None], qvel, env.sim.qvel))


def post_physics(env) -> None:
    pass


def observations(env) -> torch.Tensor:
    # (N, 4): cart position, pole angle, cart velocity, pole angular velocity
    return torch.cat([env.sim.qpos, env.sim.qvel], dim=1)


def terminated(env) -> torch.Tensor:
    q = env.sim.qpos
    return (q[:, 1].abs() > MAX_ANGLE) | (q[:, 0].abs() > MAX_CART)


def task_metric(env) -> torch.Tensor:
    # Summed over the episode: control steps spent upright.
    return torch.ones(env.num_envs, device=env.device)


def reward_state(env) -> dict[str, torch.Tensor]:
    q, v = env.sim.qpos, env.sim.qvel
    return {
        "cart_pos": q[:, 0],
        "cart_vel": v[:, 0],
        "pole_angle": q[:, 1],
        "pole_angvel": v[:, 1],
        "actions": env.actions,
        "terminated": env.last_terminated,
        "dt": env.dt_tensor,
    }


REWARD_STATE_DOC = {
    "cart_pos": "(N,) cart position along the rail, m (0 = centre; the episode fails beyond +-1.8)",
    "cart_vel": "(N,) cart velocity, m/s",
    "pole_angle": "(N,) pole angle from upright, rad (the episode fails beyond +-0.4)",
    "pole_angvel": "(N,) pole angular velocity, rad/s",
    "actions": "(N, 1) the policy's action in [-1, 1] (force on the cart)",
    "terminated": "(N,) bool, True where the pole fell or the cart left the rail this step",
    "dt": "() control step, s",
}

TASK = Task(
    name="cartpole",
    mjcf=HERE / "cartpole.xml",
    description="balance a pole on a cart so that the pole stays upright",
    num_obs=4,
    frame_skip=2,
    episode_length=500,
    action_scale=1.0,
    setup=setup,
    reset=reset,
    post_physics=post_physics,
    observations=observations,
    terminated=terminated,
    task_metric=task_metric,
    metric_reduction="sum",
    metric_doc="control steps the pole stayed upright in an episode (max 500 = 10 s)",
    reward_state=reward_state,
    reward_state_doc=REWARD_STATE_DOC,
    human_reward=shipped_path("rewards", "cartpole", "human.py"),
    candidates_dir=shipped_path("rewards", "cartpole"),
    physics=PhysicsOptions(integrator="euler"),
    default_num_envs=4096,
    n_iters=150,  # Isaac Lab's cartpole trains in 150 iterations of 4096 worlds; our curves: docs/results.md
)
