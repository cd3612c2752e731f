"""Run-forward locomotion, shared by the ant and humanoid tasks (Isaac Gym's Ant/Humanoid recipe).

A far target sits at x = 1000 m. The potential is -distance_to_target / dt, so the per-step change
of potential (``progress``) is the speed toward the target in m/s: the task metric, averaged over
the episode, as in Eureka/ORSO. Everything is read from qpos/qvel of the root free joint and the
hinge joints, so no kinematics pass is needed per step. Every per-joint quantity (joint positions,
velocities, limits, scaled positions; in the observations and in the reward state) is in *actuator
order*, the order of the actions, so ``actions * dof_vel`` pairs each motor with its own joint
(MuJoCo's actuator-to-joint map ``actuator_trnid``; the ant's actuators run hip_4, ankle_4, hip_1, ...
while its joints run hip_1, ankle_1, ...).

The per-world math is four Warp kernels: the torso frame (up and heading axes, local velocities,
direction to the target) for the observations and for the reward state, the potentials, and the
masked reset. One launch each instead of ~110 small torch ops per step in all (every torch op is a
kernel launch from Python, or a node of the step's CUDA graph).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import torch
import warp as wp

from orso_warp.task import PhysicsOptions, Task, shipped_path
from orso_warp.task_utils import DeviceConstants, actuated_joints

TARGET_X = 1000.0
NUM_ROOT_OBS = 14
"""Observations before the joint blocks: height, local linear (3) and angular (3) velocity, up_z,
heading_proj, sin and cos of the angle to the target, gravity in the torso frame (3)."""


# -- the torso frame, per world ------------------------------------------------------------------
# qpos[i, 0:7] is the root free joint (position, quaternion w x y z); qvel[i, 0:6] its linear velocity
# in the world frame and angular velocity in the body frame (MuJoCo's free-joint convention).
@wp.func
def _torso_quat(qpos: wp.array2d(dtype=float), i: int) -> wp.quat:
    return wp.quat(qpos[i, 4], qpos[i, 5], qpos[i, 6], qpos[i, 3])  # Warp's quat is x, y, z, w


@wp.func
def _horizontal_unit(v: wp.vec3) -> wp.vec3:
    h = wp.vec3(v[0], v[1], 0.0)
    return h / wp.max(wp.length(h), 1e-6)


@wp.func
def _target_direction(qpos: wp.array2d(dtype=float), target: wp.array2d(dtype=float), i: int) -> wp.vec3:
    """Unit horizontal direction from the torso to the target, in the world frame."""
    return _horizontal_unit(wp.vec3(target[i, 0] - qpos[i, 0], target[i, 1] - qpos[i, 1], 0.0))


@wp.func
def _heading_proj(heading: wp.vec3, to_target: wp.vec3) -> float:
    """Cosine of the angle between the torso's horizontal heading (its local x in the world) and the target direction."""
    return wp.dot(_horizontal_unit(heading), to_target)


@wp.func
def _dof_pos_scaled(qpos: wp.array2d(dtype=float), qadr: wp.array(dtype=int), lower: wp.array(dtype=float),
                    upper: wp.array(dtype=float), i: int, j: int) -> float:  # fmt: skip
    """Joint j (actuator order; its qpos address ``qadr[j]``) mapped to [-1, 1] over its range."""
    return 2.0 * (qpos[i, qadr[j]] - lower[j]) / (upper[j] - lower[j]) - 1.0


@wp.func
def _potential(qpos: wp.array2d(dtype=float), target: wp.array2d(dtype=float), i: int, dt: float) -> float:
    """-(horizontal distance to the target) / dt: its change over one step is the speed toward it."""
    return -wp.length(wp.vec2(target[i, 0] - qpos[i, 0], target[i, 1] - qpos[i, 1])) / dt


@wp.kernel
def _update_potentials_kernel(
    qpos: wp.array2d(dtype=float),
    target: wp.array2d(dtype=float),
    dt: float,
    potentials: wp.array(dtype=float),
    prev_potentials: wp.array(dtype=float),
):
    i = wp.tid()
    prev_potentials[i] = potentials[i]
    potentials[i] = _potential(qpos, target, i, dt)


@wp.kernel
def _reset_kernel(
    mask: wp.array(dtype=bool),
    init_qpos: wp.array(dtype=float),
    uniform_qpos: wp.array2d(dtype=float),
    uniform_qvel: wp.array2d(dtype=float),
    noise: float,
    dt: float,
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    target: wp.array2d(dtype=float),
    potentials: wp.array(dtype=float),
    prev_potentials: wp.array(dtype=float),
):
    """Masked worlds: the initial pose with uniform +-noise on the joints, +-noise on every velocity."""
    i = wp.tid()
    if not mask[i]:
        return
    for k in range(qpos.shape[1]):
        x = init_qpos[k]
        if k >= 7:  # hinge joints; the root keeps its initial position and orientation
            x += (2.0 * uniform_qpos[i, k - 7] - 1.0) * noise
        qpos[i, k] = x
    for k in range(qvel.shape[1]):
        qvel[i, k] = (2.0 * uniform_qvel[i, k] - 1.0) * noise
    target[i, 2] = init_qpos[2]  # the target at torso height (the potential only reads x, y)
    p = _potential(qpos, target, i, dt)
    potentials[i] = p
    prev_potentials[i] = p


@wp.kernel
def _observations_kernel(
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    target: wp.array2d(dtype=float),
    qadr: wp.array(dtype=int),
    dadr: wp.array(dtype=int),
    lower: wp.array(dtype=float),
    upper: wp.array(dtype=float),
    actions: wp.array2d(dtype=float),
    obs: wp.array2d(dtype=float),
):
    """The policy observation, (N, 14 + 3 J): see the layout in ``observations`` below."""
    i = wp.tid()
    q = _torso_quat(qpos, i)
    to_target = _target_direction(qpos, target, i)
    vel_local = wp.quat_rotate_inv(q, wp.vec3(qvel[i, 0], qvel[i, 1], qvel[i, 2]))
    target_local = wp.quat_rotate_inv(q, to_target)
    angle_to_target = wp.atan2(target_local[1], target_local[0])
    obs[i, 0] = qpos[i, 2]  # torso height
    for k in range(3):
        obs[i, 1 + k] = vel_local[k]
        obs[i, 4 + k] = qvel[i, 3 + k] * 0.25  # angular velocity, already in the body frame
    obs[i, 7] = wp.quat_rotate(q, wp.vec3(0.0, 0.0, 1.0))[2]  # up_z
    obs[i, 8] = _heading_proj(wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0)), to_target)
    obs[i, 9] = wp.sin(angle_to_target)
    obs[i, 10] = wp.cos(angle_to_target)
    gravity = wp.quat_rotate_inv(q, wp.vec3(0.0, 0.0, -1.0))  # which way the torso leans
    for k in range(3):
        obs[i, 11 + k] = gravity[k]
    nj = lower.shape[0]
    for j in range(nj):
        obs[i, NUM_ROOT_OBS + j] = _dof_pos_scaled(qpos, qadr, lower, upper, i, j)
        obs[i, NUM_ROOT_OBS + nj + j] = qvel[i, dadr[j]] * 0.1
        obs[i, NUM_ROOT_OBS + 2 * nj + j] = actions[i, j]


@wp.kernel
def _reward_frame_kernel(
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    target: wp.array2d(dtype=float),
    qadr: wp.array(dtype=int),
    dadr: wp.array(dtype=int),
    lower: wp.array(dtype=float),
    upper: wp.array(dtype=float),
    up: wp.array2d(dtype=float),
    heading: wp.array2d(dtype=float),
    heading_proj: wp.array(dtype=float),
    ang_velocity_world: wp.array2d(dtype=float),
    projected_gravity: wp.array2d(dtype=float),
    dof_pos: wp.array2d(dtype=float),
    dof_vel: wp.array2d(dtype=float),
    dof_pos_scaled: wp.array2d(dtype=float),
):
    """The reward state's torso-frame entries (documented in ``locomotion_reward_state_doc``)."""
    i = wp.tid()
    q = _torso_quat(qpos, i)
    up_i = wp.quat_rotate(q, wp.vec3(0.0, 0.0, 1.0))
    heading_i = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    ang_world_i = wp.quat_rotate(q, wp.vec3(qvel[i, 3], qvel[i, 4], qvel[i, 5]))
    gravity_i = wp.quat_rotate_inv(q, wp.vec3(0.0, 0.0, -1.0))
    for k in range(3):
        up[i, k] = up_i[k]
        heading[i, k] = heading_i[k]
        ang_velocity_world[i, k] = ang_world_i[k]
        projected_gravity[i, k] = gravity_i[k]
    heading_proj[i] = _heading_proj(heading_i, _target_direction(qpos, target, i))
    for j in range(lower.shape[0]):  # actuator order
        dof_pos[i, j] = qpos[i, qadr[j]]
        dof_vel[i, j] = qvel[i, dadr[j]]
        dof_pos_scaled[i, j] = _dof_pos_scaled(qpos, qadr, lower, upper, i, j)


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
    n_iters: int = 1000
    """PPO iterations of one full training with 4096 worlds (Task.n_iters)."""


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
        "projected_gravity": "(N, 3) unit gravity direction in the torso frame (upright: (0, 0, -1)): which way it leans",
        "heading_proj": "(N,) cosine of the angle between the torso's heading and the direction to the target",
        "dof_pos": f"(N, {j}) joint angles of the {j} actuated hinge joints, rad, in actuator order (column k is "
                   "the joint that actions[:, k] drives)",
        "dof_vel": f"(N, {j}) joint angular velocities, rad/s, actuator order (actions * dof_vel is per-motor power)",
        "dof_pos_scaled": f"(N, {j}) joint angles mapped to [-1, 1] over each joint's range (+-1 = at a limit), "
                          "actuator order",
        "dof_limit_lower": f"({j},) lower joint limits, rad, actuator order",
        "dof_limit_upper": f"({j},) upper joint limits, rad, actuator order",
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
    joints, qadr, dadr = actuated_joints(mjm)  # actuator order: the joint actuator k drives
    if sorted(joints.tolist()) != list(range(1, mjm.njnt)):
        raise ValueError(f"{spec.mjcf}: locomotion needs one actuator per hinge joint (actuated joints: {joints})")
    consts = DeviceConstants(
        lower=torch.tensor(mjm.jnt_range[joints, 0], dtype=torch.float32),
        upper=torch.tensor(mjm.jnt_range[joints, 1], dtype=torch.float32),
        qadr=torch.tensor(qadr, dtype=torch.int32),
        dadr=torch.tensor(dadr, dtype=torch.int32),
        init_qpos=torch.tensor(mjm.qpos0, dtype=torch.float32),
    )

    def const(env) -> dict[str, torch.Tensor]:
        return consts.on(env.device)

    def setup(env) -> dict[str, torch.Tensor]:
        n, dev = env.num_envs, env.device
        return {
            "potentials": torch.zeros(n, device=dev),
            "prev_potentials": torch.zeros(n, device=dev),
            "target": torch.tensor([TARGET_X, 0.0, 0.0], device=dev).repeat(n, 1),
        }

    def reset(env, mask: torch.Tensor) -> None:
        n, b = env.num_envs, env.buffers
        uniform_qpos, uniform_qvel = env.rand(n, num_dofs), env.rand(n, mjm.nv)
        env.launch_kernel(_reset_kernel, mask, const(env)["init_qpos"], uniform_qpos, uniform_qvel, spec.reset_noise,
                          env.dt, env.sim.qpos, env.sim.qvel, b["target"], b["potentials"], b["prev_potentials"])  # fmt: skip

    def post_physics(env) -> None:
        b = env.buffers
        env.launch_kernel(_update_potentials_kernel, env.sim.qpos, b["target"], env.dt, b["potentials"], b["prev_potentials"])

    def observations(env) -> torch.Tensor:
        # Layout: torso height, local linear velocity (3), body angular velocity * 0.25 (3), up_z,
        # heading_proj, sin and cos of the angle to the target in the torso frame, gravity in the torso
        # frame (3), then per joint in actuator order: dof_pos_scaled (J), joint velocity * 0.1 (J), the
        # last actions (J).
        obs = torch.empty(env.num_envs, NUM_ROOT_OBS + 3 * num_dofs, device=env.device)
        c = const(env)
        env.launch_kernel(_observations_kernel, env.sim.qpos, env.sim.qvel, env.buffers["target"], c["qadr"],
                          c["dadr"], c["lower"], c["upper"], env.actions, obs)  # fmt: skip
        return obs

    def terminated(env) -> torch.Tensor:
        return env.sim.qpos[:, 2] < spec.termination_height

    def task_metric(env) -> torch.Tensor:
        return env.buffers["potentials"] - env.buffers["prev_potentials"]

    def reward_state(env) -> dict[str, torch.Tensor]:
        n, dev, c = env.num_envs, env.device, const(env)
        up, heading, ang_world, gravity = (torch.empty(n, 3, device=dev) for _ in range(4))
        heading_proj = torch.empty(n, device=dev)
        dof_pos, dof_vel, dof_scaled = (torch.empty(n, num_dofs, device=dev) for _ in range(3))
        env.launch_kernel(_reward_frame_kernel, env.sim.qpos, env.sim.qvel, env.buffers["target"], c["qadr"],
                          c["dadr"], c["lower"], c["upper"], up, heading, heading_proj, ang_world, gravity, dof_pos,
                          dof_vel, dof_scaled)  # fmt: skip
        qvel = env.sim.qvel
        b = env.buffers
        return {
            "torso_position": env.sim.qpos[:, 0:3],
            "torso_rotation": env.sim.qpos[:, 3:7],
            "torso_velocity": qvel[:, 0:3],
            "torso_ang_velocity": ang_world,
            "up_vector": up,
            "heading_vector": heading,
            "up_proj": up[:, 2],
            "projected_gravity": gravity,
            "heading_proj": heading_proj,
            "dof_pos": dof_pos,
            "dof_vel": dof_vel,
            "dof_pos_scaled": dof_scaled,
            "dof_limit_lower": c["lower"],
            "dof_limit_upper": c["upper"],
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
        num_obs=NUM_ROOT_OBS + 3 * num_dofs,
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
        n_iters=spec.n_iters,
    )
