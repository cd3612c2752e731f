"""FrankaCabinet: a Franka Panda opens the top drawer of a cabinet by its handle (Isaac Gym's FrankaCabinet).

Task metric: 1 if the drawer was opened more than 0.39 m (of its 0.4 m travel) at any step of the
episode, else 0; its mean over episodes is the fraction of successful episodes, as Eureka/ORSO report.
(The per-step value is 1 on the first step past 0.39 m, summed over the episode.)
One control step = 0.02 s; an episode times out after 500 steps = 10 s, and fails (Isaac Gym's reset
rule) when a finger gets more than 4 cm past the handle toward the cabinet.
Actions (9, actuator order: joint1-7, the two fingers): target velocities. Each joint's position target
moves by action x 2 rad/s (fingers: action x 0.2 m/s) and is held by a stiff servo (see the MJCF).

PPO settings: Isaac Gym's FrankaCabinetPPO.yaml (rl_games) where rsl-rl has the knob: MLP 256-128-64,
horizon 16, 8 epochs, 8 minibatches (its 4096 x 16 / 8192), learning rate 5e-4, adaptive with KL 0.008,
1500 iterations (its max_epochs, same 4096 worlds).
Its reward_shaper scale_value 0.01 as ``reward_scale`` (the learner sees every candidate's reward x 0.01;
rsl-rl has no value normalisation, and its value clipping cannot follow returns in the hundreds).
"""

from pathlib import Path

import mujoco
import numpy as np
import torch
import warp as wp

from orso_warp.task import Task, shipped_path
from orso_warp.task_utils import DeviceConstants, actuated_joints, write_wxyz

HERE = Path(__file__).parent
MJCF = HERE / "franka_cabinet.xml"
OPEN_DIST = 0.39  # m: the drawer counts as opened beyond this (Isaac Gym's 0.39 of 0.4 m)
PAST_HANDLE = 0.04  # m: a finger this far past the handle toward the cabinet ends the episode
DEFAULT_POSE = [0.0, -0.7431, 0.0, -2.5497, 0.0, 3.3774, -0.7854, 0.04, 0.04]
"""Reset pose: the gripper level, 0.25 m in front of the handle, fingers open (grasp point (0.45, 0, 0.7))."""
RESET_NOISE = 0.125  # rad: uniform +- on each arm joint at reset (Isaac Gym's 0.25 x (u - 0.5))
ARM_SPEED, FINGER_SPEED = 2.0, 0.2  # rad/s and m/s of the targets at action +-1

_mjm = mujoco.MjModel.from_xml_path(str(MJCF))
_, DOF_QADR, DOF_VADR = actuated_joints(_mjm)
NJ = len(DOF_QADR)
DRAWER_QADR, DRAWER_VADR = int(_mjm.joint("drawer").qposadr[0]), int(_mjm.joint("drawer").dofadr[0])
HAND, GRASP, HANDLE = (_mjm.body(b).id for b in ("hand", "grasp", "handle"))
LPAD, RPAD = _mjm.body("left_pad").id, _mjm.body("right_pad").id
NUM_OBS = 2 * NJ + 5
_joints = _mjm.actuator_trnid[:, 0]
CONSTS = DeviceConstants(
    qadr=torch.tensor(DOF_QADR, dtype=torch.int32), vadr=torch.tensor(DOF_VADR, dtype=torch.int32),
    actadr=torch.tensor(_mjm.actuator_actadr, dtype=torch.int32),
    lower=torch.tensor(_mjm.jnt_range[_joints, 0], dtype=torch.float32),
    upper=torch.tensor(_mjm.jnt_range[_joints, 1], dtype=torch.float32),
    default=torch.tensor(DEFAULT_POSE, dtype=torch.float32),
    noise=torch.tensor([RESET_NOISE] * 7 + [0.0, 0.0], dtype=torch.float32),
    drawer_inward=torch.tensor([1.0, 0.0, 0.0]), drawer_up=torch.tensor([0.0, 0.0, 1.0]),
    open_dist=torch.tensor(OPEN_DIST),
)  # fmt: skip
assert np.allclose(_mjm.actuator_gear[:, 0], 1.0)


@wp.func
def _xquat(xquat: wp.array3d(dtype=float), i: int, b: int) -> wp.quat:
    return wp.quat(xquat[i, b, 1], xquat[i, b, 2], xquat[i, b, 3], xquat[i, b, 0])


@wp.func
def _xpos(xpos: wp.array3d(dtype=float), i: int, b: int) -> wp.vec3:
    return wp.vec3(xpos[i, b, 0], xpos[i, b, 1], xpos[i, b, 2])


@wp.kernel
def _frame_kernel(
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    act: wp.array2d(dtype=float),
    xpos: wp.array3d(dtype=float),
    xquat: wp.array3d(dtype=float),
    qadr: wp.array(dtype=int),
    vadr: wp.array(dtype=int),
    actadr: wp.array(dtype=int),
    lower: wp.array(dtype=float),
    upper: wp.array(dtype=float),
    grasp_pos: wp.array2d(dtype=float),
    grasp_rot: wp.array2d(dtype=float),
    forward: wp.array2d(dtype=float),
    up: wp.array2d(dtype=float),
    handle_pos: wp.array2d(dtype=float),
    lpad: wp.array2d(dtype=float),
    rpad: wp.array2d(dtype=float),
    dof_pos: wp.array2d(dtype=float),
    dof_vel: wp.array2d(dtype=float),
    dof_scaled: wp.array2d(dtype=float),
    targets: wp.array2d(dtype=float),
    obs: wp.array2d(dtype=float),
):
    """The gripper and handle frames, per-joint entries in actuator order, and the observation:
    dof_pos_scaled (9), dof_vel * 0.1 (9), handle_pos - grasp_pos (3), drawer opening, its velocity
    (Isaac Gym's FrankaCabinet layout)."""
    i = wp.tid()
    q = _xquat(xquat, i, HAND)
    write_wxyz(grasp_rot, i, 0, q)
    f = wp.quat_rotate(q, wp.vec3(0.0, 0.0, 1.0))
    u = wp.quat_rotate(q, wp.vec3(0.0, 1.0, 0.0))
    g = _xpos(xpos, i, GRASP)
    h = _xpos(xpos, i, HANDLE)
    for k in range(3):
        grasp_pos[i, k] = g[k]
        forward[i, k] = f[k]
        up[i, k] = u[k]
        handle_pos[i, k] = h[k]
        lpad[i, k] = xpos[i, LPAD, k]
        rpad[i, k] = xpos[i, RPAD, k]
        obs[i, 2 * NJ + k] = h[k] - g[k]
    for j in range(NJ):
        x = qpos[i, qadr[j]]
        s = 2.0 * (x - lower[j]) / (upper[j] - lower[j]) - 1.0
        v = qvel[i, vadr[j]]
        dof_pos[i, j] = x
        dof_vel[i, j] = v
        dof_scaled[i, j] = s
        targets[i, j] = act[i, actadr[j]]
        obs[i, j] = s
        obs[i, NJ + j] = v * 0.1
    obs[i, 2 * NJ + 3] = qpos[i, DRAWER_QADR]
    obs[i, 2 * NJ + 4] = qvel[i, DRAWER_VADR]


@wp.kernel
def _progress_kernel(qpos: wp.array2d(dtype=float), xpos: wp.array3d(dtype=float), opened: wp.array(dtype=bool),
                     newly_opened: wp.array(dtype=float), past_handle: wp.array(dtype=bool)):  # fmt: skip
    """Whether the drawer opened past OPEN_DIST for the first time this episode; a finger past the handle."""
    i = wp.tid()
    now = qpos[i, DRAWER_QADR] > OPEN_DIST
    newly_opened[i] = wp.where(now and not opened[i], 1.0, 0.0)
    opened[i] = opened[i] or now
    h = xpos[i, HANDLE, 0] + PAST_HANDLE
    past_handle[i] = xpos[i, LPAD, 0] > h or xpos[i, RPAD, 0] > h


@wp.kernel
def _reset_kernel(mask: wp.array(dtype=bool), u: wp.array2d(dtype=float), qadr: wp.array(dtype=int),
                  actadr: wp.array(dtype=int), pose: wp.array(dtype=float), noise: wp.array(dtype=float),
                  lower: wp.array(dtype=float), upper: wp.array(dtype=float), qpos: wp.array2d(dtype=float),
                  act: wp.array2d(dtype=float), opened: wp.array(dtype=bool)):  # fmt: skip
    """Masked worlds (after MuJoCo's reset: drawer closed, at rest): the default pose with uniform noise on
    the arm, the servo targets on it."""
    i = wp.tid()
    if not mask[i]:
        return
    for j in range(qadr.shape[0]):
        x = wp.clamp(pose[j] + (2.0 * u[i, j] - 1.0) * noise[j], lower[j], upper[j])
        qpos[i, qadr[j]] = x
        act[i, actadr[j]] = x
    opened[i] = False


def _frame(env) -> dict[str, torch.Tensor]:
    n, dev, c = env.num_envs, env.device, CONSTS.on(env.device)
    out = {k: torch.empty(n, 3, device=dev) for k in ("grasp_pos", "grasp_rot", "gripper_forward", "gripper_up",
                                                       "handle_pos", "lfinger_pos", "rfinger_pos")}  # fmt: skip
    out["grasp_rot"] = torch.empty(n, 4, device=dev)
    for k in ("dof_pos", "dof_vel", "dof_pos_scaled", "dof_targets"):
        out[k] = torch.empty(n, NJ, device=dev)
    out["obs"] = torch.empty(n, NUM_OBS, device=dev)
    s = env.sim
    env.launch_kernel(_frame_kernel, s.qpos, s.qvel, s.act, s.xpos, s.xquat, c["qadr"], c["vadr"], c["actadr"],
                      c["lower"], c["upper"], *out.values())  # fmt: skip
    return out


def setup(env) -> dict[str, torch.Tensor]:
    n, dev = env.num_envs, env.device
    return {
        "opened": torch.zeros(n, dtype=torch.bool, device=dev),  # opened past OPEN_DIST this episode
        "newly_opened": torch.zeros(n, device=dev),  # ... for the first time this step (1.0)
        "past_handle": torch.zeros(n, dtype=torch.bool, device=dev),
    }


def reset(env, mask: torch.Tensor) -> None:
    c = CONSTS.on(env.device)
    env.launch_kernel(_reset_kernel, mask, env.rand(env.num_envs, NJ), c["qadr"], c["actadr"], c["default"],
                      c["noise"], c["lower"], c["upper"], env.sim.qpos, env.sim.act, env.buffers["opened"])  # fmt: skip


def post_physics(env) -> None:
    b = env.buffers
    env.launch_kernel(_progress_kernel, env.sim.qpos, env.sim.xpos, b["opened"], b["newly_opened"], b["past_handle"])


def observations(env) -> torch.Tensor:
    return _frame(env)["obs"]


def terminated(env) -> torch.Tensor:
    return env.buffers["past_handle"]


def task_metric(env) -> torch.Tensor:
    return env.buffers["newly_opened"]


def reward_state(env) -> dict[str, torch.Tensor]:
    f, q, v, c = _frame(env), env.sim.qpos, env.sim.qvel, CONSTS.on(env.device)
    del f["obs"]
    return f | {
        "drawer_pos": q[:, DRAWER_QADR],
        "drawer_vel": v[:, DRAWER_VADR],
        "drawer_inward_axis": c["drawer_inward"],
        "drawer_up_axis": c["drawer_up"],
        "dof_limit_lower": c["lower"],
        "dof_limit_upper": c["upper"],
        "opened": env.buffers["opened"],
        "open_dist": c["open_dist"],
        "actions": env.actions,
        "terminated": env.last_terminated,
        "dt": env.dt_tensor,
    }


REWARD_STATE_DOC = {
    "grasp_pos": "(N, 3) the gripper's grasp point (between the fingertips, 0.1034 m along the hand's axis), world, m",
    "grasp_rot": "(N, 4) the hand's orientation quaternion, w x y z",
    "gripper_forward": "(N, 3) the hand's approach axis (from the wrist out through the fingers) in the world",
    "gripper_up": "(N, 3) the hand's finger-opening axis in the world, toward the left finger (the upper one in "
    "the reset pose)",
    "handle_pos": "(N, 3) centre of the drawer handle's bar (horizontal, along y, radius 0.01 m), world, m",
    "lfinger_pos": "(N, 3) centre of the left finger's pad, world, m",
    "rfinger_pos": "(N, 3) centre of the right finger's pad, world, m",
    "dof_pos": "(N, 9) joint positions in actuator order (joint1-7 rad, then the two finger slides, m, 0 = closed, "
    "0.04 = open)",
    "dof_vel": "(N, 9) joint velocities, actuator order, rad/s (fingers m/s)",
    "dof_pos_scaled": "(N, 9) dof_pos mapped to [-1, 1] over each joint's range (+-1 = at a limit)",
    "dof_targets": "(N, 9) the servos' position targets, actuator order (each moves by action x speed per second)",
    "dof_limit_lower": "(9,) lower joint limits, actuator order",
    "dof_limit_upper": "(9,) upper joint limits, actuator order",
    "drawer_pos": "(N,) drawer opening, m (0 = closed, 0.4 = fully open)",
    "drawer_vel": "(N,) drawer opening velocity, m/s",
    "drawer_inward_axis": "(3,) world direction from the drawer's front into the cabinet (pulling opens against it)",
    "drawer_up_axis": "(3,) world up axis of the drawer",
    "opened": "(N,) bool, the drawer was opened beyond open_dist at some step of this episode",
    "open_dist": "() drawer opening counted as opened (the task's success), m",
    "actions": "(N, 9) the policy's actions in [-1, 1], actuator order: target velocities (+-1 = +-2 rad/s, "
    "fingers +-0.2 m/s)",
    "terminated": "(N,) bool, True where a finger got more than 4 cm past the handle toward the cabinet this step",
    "dt": "() control step, s",
}

TASK = Task(
    name="franka_cabinet",
    mjcf=MJCF,
    description="open the drawer",
    num_obs=NUM_OBS,
    frame_skip=4,  # 5 ms timestep -> 0.02 s control step
    episode_length=500,
    action_scale=[ARM_SPEED] * 7 + [FINGER_SPEED] * 2,
    setup=setup,
    reset=reset,
    post_physics=post_physics,
    observations=observations,
    terminated=terminated,
    task_metric=task_metric,
    metric_reduction="sum",
    metric_doc=f"1 if the drawer was opened more than {OPEN_DIST} m in the episode, else 0 (its mean over "
    "episodes is the success rate)",
    reward_state=reward_state,
    reward_state_doc=REWARD_STATE_DOC,
    human_reward=shipped_path("rewards", "franka_cabinet", "human.py"),
    candidates_dir=shipped_path("rewards", "franka_cabinet"),
    nconmax=16,
    njmax=80,
    needs_kinematics=True,
    n_iters=1500,
    ppo={"num_steps_per_env": 16, "hidden_dims": (256, 128, 64), "num_learning_epochs": 8, "num_mini_batches": 8,
         "learning_rate": 5e-4, "schedule": "adaptive", "desired_kl": 0.008, "reward_scale": 0.01},  # fmt: skip
)
