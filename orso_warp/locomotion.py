"""Run-forward locomotion, shared by the ant and humanoid tasks (Isaac Gym's Ant/Humanoid recipe).

A far target sits at x = 1000 m. The potential is -distance_to_target / dt, so the per-step change
of potential (``progress``) is the speed toward the target in m/s: the task metric, averaged over
the episode, as in Eureka/ORSO. Everything is read from qpos/qvel of the root free joint and the
hinge joints, so no kinematics pass is needed per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import torch

from orso_warp.sim import PhysicsOptions
from orso_warp.task import Task, quat_rotate, quat_rotate_inverse, shipped_path

TARGET_X = 1000.0


@dataclass
class LocomotionSpec:
    """What differs between the ant and the humanoid."""

    name: str
    mjcf: Path
    description: str
    termination_height: float
    """The episode fails when the torso's z drops below this, m."""
    action_scale: float
    frame_skip: int = 5
    episode_length: int = 1000
    reset_noise: float = 0.1
    """Uniform +-noise on joint positions (rad) and velocities at reset."""
    nconmax: int = 16
    njmax: int = 64


def locomotion_reward_state_doc(num_dofs: int) -> dict[str, str]:
    j = num_dofs
    return {
        "torso_position": "(N, 3) torso (root body) position in the world, m; z is height",
        "torso_rotation": "(N, 4) torso orientation quaternion, w x y z",
        "torso_velocity": "(N, 3) torso linear velocity in the world frame, m/s",
        "torso_ang_velocity": "(N, 3) torso angular velocity in the world frame, rad/s",
        "up_vector": "(N, 3) torso's local z axis expressed in the world (upright: (0, 0, 1))",
        "heading_vector": "(N, 3) torso's local x axis (forward) expressed in the world",
        "up_proj": "(N,) z component of up_vector: 1 upright, 0 lying, -1 upside down",
        "heading_proj": "(N,) cosine of the angle between the torso's heading and the direction to the target",
        "dof_pos": f"(N, {j}) joint angles of the {j} actuated hinge joints, rad",
        "dof_vel": f"(N, {j}) joint angular velocities, rad/s",
        "dof_pos_scaled": f"(N, {j}) joint angles mapped to [-1, 1] over each joint's range (+-1 = at a limit)",
        "dof_limit_lower": f"({j},) lower joint limits, rad",
        "dof_limit_upper": f"({j},) upper joint limits, rad",
        "potentials": "(N,) -distance_to_target / dt (the target is 1000 m ahead along +x)",
        "prev_potentials": "(N,) potentials at the previous step",
        "progress": "(N,) potentials - prev_potentials: speed toward the target this step, m/s",
        "target_position": "(N, 3) target position in the world, m",
        "actions": f"(N, {j}) the policy's actions in [-1, 1] (scaled to motor commands)",
        "terminated": "(N,) bool, True where the torso fell below the termination height this step",
        "dt": "() control step, s",
    }


def make_locomotion_task(spec: LocomotionSpec) -> Task:
    """Build a run-forward Task for a model whose first joint is a free root joint, then hinges."""
    mjm = mujoco.MjModel.from_xml_path(str(spec.mjcf))
    num_dofs = mjm.nq - 7
    lower = torch.tensor(mjm.jnt_range[1:, 0], dtype=torch.float32)
    upper = torch.tensor(mjm.jnt_range[1:, 1], dtype=torch.float32)
    init_qpos = torch.tensor(mjm.qpos0, dtype=torch.float32)
    # Device copies of the constants, made once per device: a torch.tensor(...) or .to(cuda) inside
    # the step would be a blocking host-to-device copy, i.e. a host sync on every env step.
    device_consts: dict[torch.device, dict[str, torch.Tensor]] = {}

    def const(env) -> dict[str, torch.Tensor]:
        c = device_consts.get(env.device)
        if c is None:
            dev = env.device
            c = device_consts[env.device] = {
                "lower": lower.to(dev), "upper": upper.to(dev), "init_qpos": init_qpos.to(dev),
                "ez": torch.tensor([0.0, 0.0, 1.0], device=dev), "ex": torch.tensor([1.0, 0.0, 0.0], device=dev),
                "flat": torch.tensor([1.0, 1.0, 0.0], device=dev),
            }  # fmt: skip
        return c

    def setup(env) -> dict[str, torch.Tensor]:
        n, dev = env.num_envs, env.device
        return {
            "potentials": torch.zeros(n, device=dev),
            "prev_potentials": torch.zeros(n, device=dev),
            "target": torch.tensor([TARGET_X, 0.0, 0.0], device=dev).repeat(n, 1),
        }

    def potential(env) -> torch.Tensor:
        to_target = env.buffers["target"][:, :2] - env.sim.qpos[:, :2]
        return -torch.linalg.norm(to_target, dim=1) / env.dt

    def reset(env, mask: torch.Tensor) -> None:
        n = env.num_envs
        noise = spec.reset_noise
        qpos = const(env)["init_qpos"].repeat(n, 1)
        qpos[:, 7:] += (env.rand(n, num_dofs) * 2 - 1) * noise
        qvel = (env.rand(n, mjm.nv) * 2 - 1) * noise
        env.sim.qpos.copy_(torch.where(mask[:, None], qpos, env.sim.qpos))
        env.sim.qvel.copy_(torch.where(mask[:, None], qvel, env.sim.qvel))
        env.buffers["target"][:, 2] = torch.where(mask, qpos[:, 2], env.buffers["target"][:, 2])
        p = potential(env)
        for k in ("potentials", "prev_potentials"):
            env.buffers[k].copy_(torch.where(mask, p, env.buffers[k]))

    def post_physics(env) -> None:
        env.buffers["prev_potentials"].copy_(env.buffers["potentials"])
        env.buffers["potentials"].copy_(potential(env))

    def body_frame(env):
        q = env.sim.qpos[:, 3:7]
        n, c = env.num_envs, const(env)
        up, heading = quat_rotate(q, c["ez"].expand(n, 3)), quat_rotate(q, c["ex"].expand(n, 3))
        to_target = (env.buffers["target"] - env.sim.qpos[:, :3]) * c["flat"]  # horizontal direction
        to_target = to_target / torch.linalg.norm(to_target, dim=1, keepdim=True).clamp(min=1e-6)
        heading_flat = heading * c["flat"]
        heading_flat = heading_flat / torch.linalg.norm(heading_flat, dim=1, keepdim=True).clamp(min=1e-6)
        heading_proj = (heading_flat * to_target).sum(dim=1)
        return q, up, heading, heading_proj, to_target

    def dof_pos_scaled(env) -> torch.Tensor:
        lo, hi = const(env)["lower"], const(env)["upper"]
        return 2.0 * (env.sim.qpos[:, 7:] - lo) / (hi - lo) - 1.0

    def observations(env) -> torch.Tensor:
        q, up, heading, heading_proj, to_target = body_frame(env)
        qvel = env.sim.qvel
        lin_world = qvel[:, 0:3]  # free joint: linear velocity in world, angular in body frame
        vel_local = quat_rotate_inverse(q, lin_world)
        ang_local = qvel[:, 3:6]
        target_local = quat_rotate_inverse(q, to_target)
        angle_to_target = torch.atan2(target_local[:, 1], target_local[:, 0])
        return torch.cat(
            [
                env.sim.qpos[:, 2:3],  # torso height
                vel_local,
                ang_local * 0.25,
                up[:, 2:3],
                heading_proj[:, None],
                torch.sin(angle_to_target)[:, None],
                torch.cos(angle_to_target)[:, None],
                dof_pos_scaled(env),
                qvel[:, 6:] * 0.1,
                env.actions,
            ],
            dim=1,
        )

    def terminated(env) -> torch.Tensor:
        return env.sim.qpos[:, 2] < spec.termination_height

    def task_metric(env) -> torch.Tensor:
        return env.buffers["potentials"] - env.buffers["prev_potentials"]

    def reward_state(env) -> dict[str, torch.Tensor]:
        q, up, heading, heading_proj, _ = body_frame(env)
        qvel = env.sim.qvel
        b = env.buffers
        return {
            "torso_position": env.sim.qpos[:, 0:3],
            "torso_rotation": q,
            "torso_velocity": qvel[:, 0:3],
            "torso_ang_velocity": quat_rotate(q, qvel[:, 3:6]),
            "up_vector": up,
            "heading_vector": heading,
            "up_proj": up[:, 2],
            "heading_proj": heading_proj,
            "dof_pos": env.sim.qpos[:, 7:],
            "dof_vel": qvel[:, 6:],
            "dof_pos_scaled": dof_pos_scaled(env),
            "dof_limit_lower": const(env)["lower"],
            "dof_limit_upper": const(env)["upper"],
            "potentials": b["potentials"],
            "prev_potentials": b["prev_potentials"],
            "progress": b["potentials"] - b["prev_potentials"],
            "target_position": b["target"],
            "actions": env.actions,
            "terminated": env.last_terminated,
            "dt": env.dt_tensor,
        }

    assert math.isfinite(spec.termination_height)
    return Task(
        name=spec.name,
        mjcf=spec.mjcf,
        description=spec.description,
        num_obs=9 + 3 * num_dofs + 2,
        frame_skip=spec.frame_skip,
        episode_length=spec.episode_length,
        action_scale=spec.action_scale,
        setup=setup,
        reset=reset,
        post_physics=post_physics,
        observations=observations,
        terminated=terminated,
        task_metric=task_metric,
        metric_reduction="mean",
        metric_doc="mean speed toward a target 1000 m ahead over the episode, m/s",
        reward_state=reward_state,
        reward_state_doc=locomotion_reward_state_doc(num_dofs),
        human_reward=shipped_path("rewards", spec.name, "human.py"),
        candidates_dir=shipped_path("rewards", spec.name),
        physics=PhysicsOptions(),  # the MJCF files already carry the MuJoCo-Warp-friendly options
        nconmax=spec.nconmax,
        njmax=spec.njmax,
    )
