"""The in-hand reorientation recipe the Allegro and Shadow hand tasks share.

The recipe is Isaac Gym's AllegroHand/ShadowHand (the tasks Eureka and ORSO evaluate): a fixed hand,
palm up, holds a cube; a goal orientation is drawn uniformly from SO(3); when the cube's rotation
error to the goal falls under ``success_tolerance`` (0.1 rad) the goal counts as reached and a new
one is drawn at once, within the same episode. The episode fails when the cube falls: its centre
moves more than ``fall_dist`` from the in-hand goal position.

Task metric: goals reached per episode (the per-step value is 1 on a step that reaches a goal, summed
over the episode). Isaac Gym resets the success counter with the episode, so this is its
"consecutive successes" of one episode; Isaac's logged consecutive_successes is an EMA (factor 0.1)
of that count over the episodes that end, which ORSO's per-arm window of recent episodes replaces.

Everything per world is a Warp kernel (reset, goal bookkeeping, observations, reward-state frame),
reading qpos/qvel and the fingertip bodies' positions (so the task refreshes kinematics per step).
Per-joint entries are in actuator order: the joint of actuator k is ``actuator_trnid[k, 0]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch
import warp as wp

from orso_warp.task import PhysicsOptions, Task, shipped_path
from orso_warp.task_utils import (
    DeviceConstants,
    actuated_joints,
    free_angvel_world,
    free_linvel,
    free_pos,
    qpos_quat,
    rotation_distance,
    uniform_quat,
    write_wxyz,
    wxyz_quat,
)


# -- in-hand reorientation ----------------------------------------------------------------------------
@wp.kernel
def _reorient_reset_kernel(
    mask: wp.array(dtype=bool),
    dof_qadr: wp.array(dtype=int),
    dof_default: wp.array(dtype=float),
    lower: wp.array(dtype=float),
    upper: wp.array(dtype=float),
    obj_qadr: int,
    obj_start: wp.vec3,
    dof_noise: float,
    pos_noise: float,
    u: wp.array2d(dtype=float),
    qpos: wp.array2d(dtype=float),
    goal_rot: wp.array2d(dtype=float),
    successes: wp.array(dtype=float),
):
    """Masked worlds: joints at the default pose + uniform noise (clipped to range), cube at its start
    position + noise with a uniformly random orientation, a uniformly random goal, no successes."""
    i = wp.tid()
    if not mask[i]:
        return
    nj = dof_qadr.shape[0]
    for k in range(nj):
        x = dof_default[k] + (2.0 * u[i, k] - 1.0) * dof_noise * (upper[k] - lower[k])
        qpos[i, dof_qadr[k]] = wp.clamp(x, lower[k], upper[k])
    for k in range(3):
        qpos[i, obj_qadr + k] = obj_start[k] + (2.0 * u[i, nj + k] - 1.0) * pos_noise
    q = uniform_quat(u[i, nj + 3], u[i, nj + 4], u[i, nj + 5])
    qpos[i, obj_qadr + 3] = q[3]
    qpos[i, obj_qadr + 4] = q[0]
    qpos[i, obj_qadr + 5] = q[1]
    qpos[i, obj_qadr + 6] = q[2]
    write_wxyz(goal_rot, i, 0, uniform_quat(u[i, nj + 6], u[i, nj + 7], u[i, nj + 8]))
    successes[i] = 0.0


@wp.kernel
def _reorient_goals_kernel(
    qpos: wp.array2d(dtype=float),
    obj_qadr: int,
    goal_pos: wp.vec3,
    tolerance: float,
    u: wp.array2d(dtype=float),
    goal_rot: wp.array2d(dtype=float),
    scored_goal_rot: wp.array2d(dtype=float),
    rot_dist: wp.array(dtype=float),
    goal_dist: wp.array(dtype=float),
    reached: wp.array(dtype=bool),
    successes: wp.array(dtype=float),
):
    """Score this step against the current goal; where it is reached, count it and draw the next goal."""
    i = wp.tid()
    q = qpos_quat(qpos, i, obj_qadr + 3)
    g = wxyz_quat(goal_rot, i)
    d = rotation_distance(q, g)
    rot_dist[i] = d
    goal_dist[i] = wp.length(free_pos(qpos, i, obj_qadr) - goal_pos)
    write_wxyz(scored_goal_rot, i, 0, g)
    hit = d <= tolerance
    reached[i] = hit
    if hit:
        successes[i] = successes[i] + 1.0
        write_wxyz(goal_rot, i, 0, uniform_quat(u[i, 0], u[i, 1], u[i, 2]))


@wp.kernel
def _reorient_frame_kernel(
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    xpos: wp.array3d(dtype=float),
    dof_qadr: wp.array(dtype=int),
    dof_vadr: wp.array(dtype=int),
    lower: wp.array(dtype=float),
    upper: wp.array(dtype=float),
    tip_body: wp.array(dtype=int),
    goal_rot: wp.array2d(dtype=float),
    actions: wp.array2d(dtype=float),
    obj_qadr: int,
    obj_vadr: int,
    goal_pos: wp.vec3,
    dof_pos: wp.array2d(dtype=float),
    dof_vel: wp.array2d(dtype=float),
    dof_pos_scaled: wp.array2d(dtype=float),
    obj_angvel: wp.array2d(dtype=float),
    fingertip_pos: wp.array3d(dtype=float),
    obs: wp.array2d(dtype=float),
):
    """The reward state's derived entries (per-joint ones in actuator order, the cube's world angular
    velocity, fingertip positions) and the observation, (N, 3 J + 21 + 3 F), laid out as documented in
    ``make_reorientation_task``'s observations."""
    i = wp.tid()
    nj = dof_qadr.shape[0]
    for k in range(nj):
        xk = qpos[i, dof_qadr[k]]
        vk = qvel[i, dof_vadr[k]]
        sk = 2.0 * (xk - lower[k]) / (upper[k] - lower[k]) - 1.0
        dof_pos[i, k] = xk
        dof_vel[i, k] = vk
        dof_pos_scaled[i, k] = sk
        obs[i, k] = sk
        obs[i, nj + k] = vk * 0.2
        obs[i, 2 * nj + 21 + 3 * tip_body.shape[0] + k] = actions[i, k]
    c = 2 * nj
    p = free_pos(qpos, i, obj_qadr)
    q = qpos_quat(qpos, i, obj_qadr + 3)
    g = wxyz_quat(goal_rot, i)
    v = free_linvel(qvel, i, obj_vadr)
    w = free_angvel_world(qvel, q, i, obj_vadr)
    for k in range(3):
        obj_angvel[i, k] = w[k]
        obs[i, c + k] = p[k] - goal_pos[k]
        obs[i, c + 7 + k] = v[k]
        obs[i, c + 10 + k] = w[k] * 0.2
    write_wxyz(obs, i, c + 3, q)
    write_wxyz(obs, i, c + 13, g)
    write_wxyz(obs, i, c + 17, q * wp.quat_inverse(g))
    for f in range(tip_body.shape[0]):
        for k in range(3):
            t = xpos[i, tip_body[f], k]
            fingertip_pos[i, f, k] = t
            obs[i, c + 21 + 3 * f + k] = t - p[k]


@dataclass
class ReorientationSpec:
    """What differs between the Allegro and the Shadow hand."""

    name: str
    mjcf: Path
    object_joint: str
    """The cube's free joint."""
    fingertips: list[str]
    """Bodies whose origins are the fingertips (reward state and observations)."""
    default_pose: dict[str, float]
    """Reset joint positions by joint name (others: 0 clipped to the joint's range, Isaac Gym's default)."""
    frame_skip: int
    episode_length: int
    nconmax: int
    njmax: int
    description: str = "spin the object to a target orientation"
    success_tolerance: float = 0.1
    """Rotation error under which a goal counts as reached, rad (Isaac Gym's 0.1)."""
    fall_dist: float = 0.24
    """The episode fails when the cube's centre is farther than this from the goal position, m (Isaac's 0.24)."""
    dof_noise: float = 0.1
    """Reset noise on each joint, as a fraction of its range (uniform +-)."""
    pos_noise: float = 0.01
    """Reset noise on the cube's position, m (uniform +- per axis)."""
    n_iters: int = 1000
    """PPO iterations of one full training (Task.n_iters)."""
    ppo: dict[str, Any] = field(default_factory=dict)
    """PPO settings other than PPOConfig's defaults (Task.ppo): Isaac Gym's rl_games settings of the task."""


def reorientation_num_obs(num_actuated: int, num_fingertips: int) -> int:
    return 3 * num_actuated + 21 + 3 * num_fingertips


def reorientation_reward_state_doc(j: int, f: int, joints: str) -> dict[str, str]:
    return {
        "object_pos": "(N, 3) cube centre in the world, m",
        "object_rot": "(N, 4) cube orientation quaternion, w x y z",
        "object_linvel": "(N, 3) cube linear velocity, world frame, m/s",
        "object_angvel": "(N, 3) cube angular velocity, world frame, rad/s",
        "goal_pos": "(3,) where the cube should stay: its in-hand position at reset, world frame, m",
        "goal_rot": "(N, 4) the goal orientation this step was scored against, w x y z (a reached goal is "
        "replaced by a new random one right after this step)",
        "rot_dist": "(N,) rotation angle between object_rot and goal_rot, rad in [0, pi]: "
        "2 asin(|vec(object_rot * conj(goal_rot))|)",
        "goal_dist": "(N,) distance from the cube centre to goal_pos, m (the episode fails beyond fall_dist)",
        "goal_reached": "(N,) bool, True where rot_dist <= success_tolerance this step (a success)",
        "successes": "(N,) float, goals reached so far this episode, this step's included",
        "fingertip_pos": f"(N, {f}, 3) fingertip positions in the world ({joints.split(';')[1].strip()}), m",
        "dof_pos": f"(N, {j}) positions of the {j} actuated joints in actuator order "
        f"({joints.split(';')[0].strip()}), rad",
        "dof_vel": f"(N, {j}) velocities of the actuated joints, actuator order, rad/s",
        "dof_pos_scaled": f"(N, {j}) dof_pos mapped to [-1, 1] over each joint's range (+-1 = at a limit)",
        "dof_limit_lower": f"({j},) lower joint limits, actuator order, rad",
        "dof_limit_upper": f"({j},) upper joint limits, actuator order, rad",
        "actions": f"(N, {j}) the policy's actions in [-1, 1], actuator order: joint position targets, "
        "-1/+1 = the joint's lower/upper limit",
        "success_tolerance": "() rotation error under which a goal counts as reached, rad",
        "fall_dist": "() goal_dist beyond which the cube counts as dropped, m",
        "terminated": "(N,) bool, True where the cube was dropped this step",
        "dt": "() control step, s",
    }


def make_reorientation_task(spec: ReorientationSpec, joints_doc: str) -> Task:
    """An in-hand reorientation Task for a fixed hand with joint position actuators and a free cube.

    ``joints_doc``: "<actuator order, e.g. ff0-3, mf0-3, ...>; <fingertip order>", shown in the
    reward-state document.
    """
    mjm = mujoco.MjModel.from_xml_path(str(spec.mjcf))
    joints, qadr, vadr = actuated_joints(mjm)
    nj = len(joints)
    lower, upper = mjm.jnt_range[joints, 0], mjm.jnt_range[joints, 1]
    default = np.clip(0.0, lower, upper)
    for name, value in spec.default_pose.items():
        default[list(joints).index(mjm.joint(name).id)] = value
    obj = mjm.joint(spec.object_joint)
    obj_qadr, obj_vadr = int(obj.qposadr[0]), int(obj.dofadr[0])
    tips = [mjm.body(b).id for b in spec.fingertips]
    goal_pos = wp.vec3(*mjm.qpos0[obj_qadr : obj_qadr + 3])
    num_obs = reorientation_num_obs(nj, len(tips))
    consts = DeviceConstants(
        qadr=torch.tensor(qadr, dtype=torch.int32), vadr=torch.tensor(vadr, dtype=torch.int32),
        lower=torch.tensor(lower, dtype=torch.float32), upper=torch.tensor(upper, dtype=torch.float32),
        default=torch.tensor(default, dtype=torch.float32), tips=torch.tensor(tips, dtype=torch.int32),
        goal_pos=torch.tensor(mjm.qpos0[obj_qadr : obj_qadr + 3], dtype=torch.float32),
        tolerance=torch.tensor(spec.success_tolerance), fall_dist=torch.tensor(spec.fall_dist),
    )  # fmt: skip

    def setup(env) -> dict[str, torch.Tensor]:
        n, dev = env.num_envs, env.device
        return {
            "goal_rot": torch.zeros(n, 4, device=dev),  # the current goal, w x y z
            "successes": torch.zeros(n, device=dev),
            # This step's scoring, written by post_physics (read by termination, metric and reward state).
            "scored_goal_rot": torch.zeros(n, 4, device=dev),
            "rot_dist": torch.zeros(n, device=dev),
            "goal_dist": torch.zeros(n, device=dev),
            "goal_reached": torch.zeros(n, dtype=torch.bool, device=dev),
        }

    def reset(env, mask: torch.Tensor) -> None:
        c, b = consts.on(env.device), env.buffers
        u = env.rand(env.num_envs, nj + 9)
        env.launch_kernel(_reorient_reset_kernel, mask, c["qadr"], c["default"], c["lower"], c["upper"], obj_qadr,
                          goal_pos, spec.dof_noise, spec.pos_noise, u, env.sim.qpos, b["goal_rot"], b["successes"])  # fmt: skip

    def post_physics(env) -> None:
        b = env.buffers
        u = env.rand(env.num_envs, 3)  # the next goal of worlds that reach theirs
        env.launch_kernel(_reorient_goals_kernel, env.sim.qpos, obj_qadr, goal_pos, spec.success_tolerance, u,
                          b["goal_rot"], b["scored_goal_rot"], b["rot_dist"], b["goal_dist"], b["goal_reached"],
                          b["successes"])  # fmt: skip

    def frame(env) -> dict[str, torch.Tensor]:
        """The observation and the reward state's derived entries, from one kernel launch."""
        n, dev, c = env.num_envs, env.device, consts.on(env.device)
        out = {
            "dof_pos": torch.empty(n, nj, device=dev),
            "dof_vel": torch.empty(n, nj, device=dev),
            "dof_pos_scaled": torch.empty(n, nj, device=dev),
            "object_angvel": torch.empty(n, 3, device=dev),
            "fingertip_pos": torch.empty(n, len(tips), 3, device=dev),
            "obs": torch.empty(n, num_obs, device=dev),
        }
        env.launch_kernel(_reorient_frame_kernel, env.sim.qpos, env.sim.qvel, env.sim.xpos, c["qadr"], c["vadr"],
                          c["lower"], c["upper"], c["tips"], env.buffers["goal_rot"], env.actions, obj_qadr, obj_vadr,
                          goal_pos, *out.values())  # fmt: skip
        return out

    def observations(env) -> torch.Tensor:
        # Layout: dof_pos_scaled (J), dof_vel * 0.2 (J), cube position - goal_pos (3), cube quaternion (4),
        # cube linear velocity (3), cube angular velocity * 0.2 (3), goal quaternion (4),
        # cube * conj(goal) (4), fingertip positions relative to the cube (3 F), last actions (J);
        # joints in actuator order, vectors in the world frame, quaternions w x y z.
        return frame(env)["obs"]

    def terminated(env) -> torch.Tensor:
        return env.buffers["goal_dist"] > spec.fall_dist

    def task_metric(env) -> torch.Tensor:
        return env.buffers["goal_reached"].float()

    def reward_state(env) -> dict[str, torch.Tensor]:
        q, v, b, c, f = env.sim.qpos, env.sim.qvel, env.buffers, consts.on(env.device), frame(env)
        return {
            "object_pos": q[:, obj_qadr : obj_qadr + 3],
            "object_rot": q[:, obj_qadr + 3 : obj_qadr + 7],
            "object_linvel": v[:, obj_vadr : obj_vadr + 3],
            "object_angvel": f["object_angvel"],
            "goal_pos": c["goal_pos"],
            "goal_rot": b["scored_goal_rot"],
            "rot_dist": b["rot_dist"],
            "goal_dist": b["goal_dist"],
            "goal_reached": b["goal_reached"],
            "successes": b["successes"],
            "fingertip_pos": f["fingertip_pos"],
            "dof_pos": f["dof_pos"],
            "dof_vel": f["dof_vel"],
            "dof_pos_scaled": f["dof_pos_scaled"],
            "dof_limit_lower": c["lower"],
            "dof_limit_upper": c["upper"],
            "actions": env.actions,
            "success_tolerance": c["tolerance"],
            "fall_dist": c["fall_dist"],
            "terminated": env.last_terminated,
            "dt": env.dt_tensor,
        }

    return Task(
        name=spec.name,
        mjcf=spec.mjcf,
        description=spec.description,
        num_obs=num_obs,
        frame_skip=spec.frame_skip,
        episode_length=spec.episode_length,
        action_scale=1.0,  # the actuators map ctrl in [-1, 1] onto each joint's range (see the MJCF)
        setup=setup,
        reset=reset,
        post_physics=post_physics,
        observations=observations,
        terminated=terminated,
        task_metric=task_metric,
        metric_reduction="sum",
        metric_doc=f"goal orientations reached in an episode (rotation error <= {spec.success_tolerance} rad; a new "
        "random goal follows each success; the episode ends when the cube drops): Isaac Gym's consecutive successes",
        reward_state=reward_state,
        reward_state_doc=reorientation_reward_state_doc(nj, len(tips), joints_doc),
        human_reward=shipped_path("rewards", spec.name, "human.py"),
        candidates_dir=shipped_path("rewards", spec.name),
        physics=PhysicsOptions(),  # the MJCF files carry the MuJoCo-Warp-friendly options
        nconmax=spec.nconmax,
        njmax=spec.njmax,
        needs_kinematics=True,
        n_iters=spec.n_iters,
        ppo=dict(spec.ppo),
    )
