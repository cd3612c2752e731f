"""BallBalance: keep a ball on a tray carried by three actuated legs (Isaac Gym's BallBalance).

Task metric: control steps the ball stays on the tray per episode (max 500; one step = 0.02 s), the
episode length at reset that Eureka/ORSO use. The ball is dropped onto the tray at reset, off centre
and moving; the episode fails when the ball is off the tray (below the tray's top plane, or beyond
its rim), and times out after 500 steps = 10 s.
Actions: one position target per leg, [-1, 1] -> a leg extension of +-0.1 m.
"""

from pathlib import Path

import mujoco
import torch
import warp as wp

from orso_warp.task import Task, shipped_path
from orso_warp.task_utils import DeviceConstants, actuated_joints, free_pos, qpos_quat, write_wxyz

HERE = Path(__file__).parent
MJCF = HERE / "ballbalance.xml"
TRAY_RADIUS = 0.25  # m, the tray's cylinder radius
TRAY_HALF_THICKNESS = 0.01
BALL_RADIUS = 0.04
LEG_STROKE = 0.1  # m: action +-1 -> leg target +-0.1 m (the position actuators' ctrlrange)
DROP_HEIGHT = 0.05  # m: the ball starts this far above resting on the tray
DROP_RADIUS = 0.12  # m: ... at a uniform point of the disc of this radius around the tray centre
DROP_SPEED = 0.3  # m/s: ... with a uniform horizontal velocity in +-0.3 per axis

_mjm = mujoco.MjModel.from_xml_path(str(MJCF))
_, LEG_QADR, LEG_VADR = actuated_joints(_mjm)
TRAY_QADR, TRAY_VADR = int(_mjm.joint("tray").qposadr[0]), int(_mjm.joint("tray").dofadr[0])
BALL_QADR, BALL_VADR = int(_mjm.joint("ball").qposadr[0]), int(_mjm.joint("ball").dofadr[0])
TRAY_Z0 = float(_mjm.qpos0[TRAY_QADR + 2])
NUM_OBS = 21
CONSTS = DeviceConstants(
    leg_qadr=torch.tensor(LEG_QADR, dtype=torch.int32), leg_vadr=torch.tensor(LEG_VADR, dtype=torch.int32),
    tray_radius=torch.tensor(TRAY_RADIUS), ball_radius=torch.tensor(BALL_RADIUS),
)  # fmt: skip


@wp.kernel
def _frame_kernel(
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    leg_qadr: wp.array(dtype=int),
    leg_vadr: wp.array(dtype=int),
    actions: wp.array2d(dtype=float),
    ball_local: wp.array2d(dtype=float),
    ball_vel_local: wp.array2d(dtype=float),
    tray_normal: wp.array2d(dtype=float),
    tray_angvel: wp.array2d(dtype=float),
    leg_pos: wp.array2d(dtype=float),
    leg_vel: wp.array2d(dtype=float),
    obs: wp.array2d(dtype=float),
):
    """The ball in the tray's frame, the tray's tilt and spin, the legs in actuator order; and the
    observation: leg_pos / stroke (3), leg_vel (3), ball_local (3), ball_vel_local (3), tray_normal (3),
    tray angular velocity (3), last actions (3)."""
    i = wp.tid()
    q = qpos_quat(qpos, i, TRAY_QADR + 3)
    top = free_pos(qpos, i, TRAY_QADR) + wp.quat_rotate(q, wp.vec3(0.0, 0.0, TRAY_HALF_THICKNESS))
    rel = wp.quat_rotate_inv(q, free_pos(qpos, i, BALL_QADR) - top)
    # The tray's own velocity at the ball is ignored: ball_vel_local is the ball's world velocity in tray axes.
    vel = wp.quat_rotate_inv(q, wp.vec3(qvel[i, BALL_VADR], qvel[i, BALL_VADR + 1], qvel[i, BALL_VADR + 2]))
    n = wp.quat_rotate(q, wp.vec3(0.0, 0.0, 1.0))
    w = wp.quat_rotate(q, wp.vec3(qvel[i, TRAY_VADR + 3], qvel[i, TRAY_VADR + 4], qvel[i, TRAY_VADR + 5]))
    for k in range(3):
        ball_local[i, k] = rel[k]
        ball_vel_local[i, k] = vel[k]
        tray_normal[i, k] = n[k]
        tray_angvel[i, k] = w[k]
        x = qpos[i, leg_qadr[k]]
        v = qvel[i, leg_vadr[k]]
        leg_pos[i, k] = x
        leg_vel[i, k] = v
        obs[i, k] = x / LEG_STROKE
        obs[i, 3 + k] = v
        obs[i, 6 + k] = rel[k]
        obs[i, 9 + k] = vel[k]
        obs[i, 12 + k] = n[k]
        obs[i, 15 + k] = w[k]
        obs[i, 18 + k] = actions[i, k]


@wp.kernel
def _reset_kernel(mask: wp.array(dtype=bool), u: wp.array2d(dtype=float), qpos: wp.array2d(dtype=float),
                  qvel: wp.array2d(dtype=float)):  # fmt: skip
    """Masked worlds (after MuJoCo's reset: tray level, legs at 0): the ball dropped from DROP_HEIGHT above
    a uniform point of the centre disc, with a uniform horizontal velocity."""
    i = wp.tid()
    if not mask[i]:
        return
    r = DROP_RADIUS * wp.sqrt(u[i, 0])
    a = 2.0 * wp.pi * u[i, 1]
    qpos[i, BALL_QADR] = r * wp.cos(a)
    qpos[i, BALL_QADR + 1] = r * wp.sin(a)
    qpos[i, BALL_QADR + 2] = TRAY_Z0 + TRAY_HALF_THICKNESS + BALL_RADIUS + DROP_HEIGHT
    write_wxyz(qpos, i, BALL_QADR + 3, wp.quat_identity())
    qvel[i, BALL_VADR] = (2.0 * u[i, 2] - 1.0) * DROP_SPEED
    qvel[i, BALL_VADR + 1] = (2.0 * u[i, 3] - 1.0) * DROP_SPEED


def _frame(env) -> dict[str, torch.Tensor]:
    n, dev, c = env.num_envs, env.device, CONSTS.on(env.device)
    out = {k: torch.empty(n, 3, device=dev) for k in ("ball_local", "ball_vel_local", "tray_normal", "tray_angvel",
                                                       "leg_pos", "leg_vel")}  # fmt: skip
    obs = torch.empty(n, NUM_OBS, device=dev)
    env.launch_kernel(_frame_kernel, env.sim.qpos, env.sim.qvel, c["leg_qadr"], c["leg_vadr"], env.actions,
                      *out.values(), obs)  # fmt: skip
    out["obs"] = obs
    return out


def setup(env) -> dict[str, torch.Tensor]:
    return {"ball_local": torch.zeros(env.num_envs, 3, device=env.device)}


def reset(env, mask: torch.Tensor) -> None:
    env.launch_kernel(_reset_kernel, mask, env.rand(env.num_envs, 4), env.sim.qpos, env.sim.qvel)


def post_physics(env) -> None:
    env.buffers["ball_local"].copy_(_frame(env)["ball_local"])


def observations(env) -> torch.Tensor:
    return _frame(env)["obs"]


def terminated(env) -> torch.Tensor:
    local = env.buffers["ball_local"]
    return (local[:, 2] < 0.0) | (torch.linalg.vector_norm(local[:, :2], dim=1) > TRAY_RADIUS + BALL_RADIUS)


def task_metric(env) -> torch.Tensor:
    # Summed over the episode: control steps with the ball on the tray.
    return torch.ones(env.num_envs, device=env.device)


def reward_state(env) -> dict[str, torch.Tensor]:
    f, q, v, c = _frame(env), env.sim.qpos, env.sim.qvel, CONSTS.on(env.device)
    local = f["ball_local"]
    return {
        "ball_pos": q[:, BALL_QADR : BALL_QADR + 3],
        "ball_vel": v[:, BALL_VADR : BALL_VADR + 3],
        "ball_pos_tray": local,
        "ball_vel_tray": f["ball_vel_local"],
        "ball_dist": torch.linalg.vector_norm(local[:, :2], dim=1),
        "tray_pos": q[:, TRAY_QADR : TRAY_QADR + 3],
        "tray_rot": q[:, TRAY_QADR + 3 : TRAY_QADR + 7],
        "tray_normal": f["tray_normal"],
        "tray_angvel": f["tray_angvel"],
        "leg_pos": f["leg_pos"],
        "leg_vel": f["leg_vel"],
        "actions": env.actions,
        "tray_radius": c["tray_radius"],
        "ball_radius": c["ball_radius"],
        "terminated": env.last_terminated,
        "dt": env.dt_tensor,
    }


REWARD_STATE_DOC = {
    "ball_pos": "(N, 3) ball centre in the world, m (the tray's top is at z = 0.51 when level and legs at 0)",
    "ball_vel": "(N, 3) ball velocity in the world, m/s",
    "ball_pos_tray": "(N, 3) ball centre relative to the centre of the tray's top face, in the tray's axes, m: "
    "x, y along the top (0, 0 = centre), z height above it (= ball_radius when resting on it)",
    "ball_vel_tray": "(N, 3) ball_vel expressed in the tray's axes, m/s",
    "ball_dist": "(N,) horizontal distance of the ball from the tray centre, |ball_pos_tray[:, :2]|, m",
    "tray_pos": "(N, 3) tray centre in the world, m",
    "tray_rot": "(N, 4) tray orientation quaternion, w x y z",
    "tray_normal": "(N, 3) the tray's up axis in the world ((0, 0, 1) when level)",
    "tray_angvel": "(N, 3) tray angular velocity in the world, rad/s",
    "leg_pos": "(N, 3) leg extensions in actuator order (legs at 90, 210, 330 degrees), m (0 = nominal, +-0.12 limits)",
    "leg_vel": "(N, 3) leg extension velocities, actuator order, m/s",
    "actions": "(N, 3) the policy's actions in [-1, 1], actuator order: leg position targets (+-1 = +-0.1 m)",
    "tray_radius": "() tray radius, m (the episode fails once the ball is beyond tray_radius + ball_radius)",
    "ball_radius": "() ball radius, m",
    "terminated": "(N,) bool, True where the ball fell off the tray this step",
    "dt": "() control step, s",
}

TASK = Task(
    name="ballbalance",
    mjcf=MJCF,
    description="keep the ball on the table top without falling",
    num_obs=NUM_OBS,
    frame_skip=4,  # 5 ms timestep -> 0.02 s control step
    episode_length=500,
    action_scale=LEG_STROKE,
    setup=setup,
    reset=reset,
    post_physics=post_physics,
    observations=observations,
    terminated=terminated,
    task_metric=task_metric,
    metric_reduction="sum",
    metric_doc="control steps the ball stayed on the tray in an episode (max 500 = 10 s)",
    reward_state=reward_state,
    reward_state_doc=REWARD_STATE_DOC,
    human_reward=shipped_path("rewards", "ballbalance", "human.py"),
    candidates_dir=shipped_path("rewards", "ballbalance"),
    nconmax=8,
    njmax=48,
)
