"""What task files share: quaternions in MuJoCo's order and free-joint state as Warp functions, the
actuated joints in actuator order, and torch constants copied to each device once.

MuJoCo stores a quaternion w x y z; Warp's ``wp.quat`` is x y z w. A free joint's qpos is position (3)
then quaternion (4); its qvel is linear velocity in the world frame (3) then angular velocity in the
body frame (3).
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch
import warp as wp


@wp.func
def qpos_quat(qpos: wp.array2d(dtype=float), i: int, adr: int) -> wp.quat:
    """The unit quaternion stored at qpos[i, adr:adr + 4] (w x y z), as a Warp quaternion."""
    return wp.normalize(wp.quat(qpos[i, adr + 1], qpos[i, adr + 2], qpos[i, adr + 3], qpos[i, adr]))


@wp.func
def write_wxyz(out: wp.array2d(dtype=float), i: int, col: int, q: wp.quat):
    """Write q as w x y z into out[i, col:col + 4]."""
    out[i, col] = q[3]
    out[i, col + 1] = q[0]
    out[i, col + 2] = q[1]
    out[i, col + 3] = q[2]


@wp.func
def wxyz_quat(a: wp.array2d(dtype=float), i: int) -> wp.quat:
    """The quaternion stored as w x y z in the row a[i, 0:4]."""
    return wp.quat(a[i, 1], a[i, 2], a[i, 3], a[i, 0])


@wp.func
def rotation_distance(q: wp.quat, goal: wp.quat) -> float:
    """Angle of the rotation taking goal to q, rad in [0, pi]: 2 asin(|vec(q * conj(goal))|) (Isaac Gym's)."""
    d = q * wp.quat_inverse(goal)
    return 2.0 * wp.asin(wp.min(wp.length(wp.vec3(d[0], d[1], d[2])), 1.0))


@wp.func
def uniform_quat(u1: float, u2: float, u3: float) -> wp.quat:
    """A uniformly distributed rotation from three uniform [0, 1) numbers (Shoemake 1992)."""
    a, b = wp.sqrt(1.0 - u1), wp.sqrt(u1)
    t1, t2 = 2.0 * wp.pi * u2, 2.0 * wp.pi * u3
    return wp.quat(a * wp.sin(t1), a * wp.cos(t1), b * wp.sin(t2), b * wp.cos(t2))


@wp.func
def free_pos(qpos: wp.array2d(dtype=float), i: int, adr: int) -> wp.vec3:
    return wp.vec3(qpos[i, adr], qpos[i, adr + 1], qpos[i, adr + 2])


@wp.func
def free_linvel(qvel: wp.array2d(dtype=float), i: int, adr: int) -> wp.vec3:
    """A free joint's linear velocity (world frame)."""
    return wp.vec3(qvel[i, adr], qvel[i, adr + 1], qvel[i, adr + 2])


@wp.func
def free_angvel_world(qvel: wp.array2d(dtype=float), q: wp.quat, i: int, adr: int) -> wp.vec3:
    """A free joint's angular velocity in the world frame (MuJoCo stores it in the body frame)."""
    return wp.quat_rotate(q, wp.vec3(qvel[i, adr + 3], qvel[i, adr + 4], qvel[i, adr + 5]))


def actuated_joints(mjm: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(joint ids, qpos addresses, dof addresses) of the joints the actuators drive, in actuator order.

    Raises if an actuator drives something other than a joint (a tendon, a site)."""
    if (mjm.actuator_trntype != mujoco.mjtTrn.mjTRN_JOINT).any():
        raise ValueError("every actuator must drive a joint (per-joint entries are in actuator order)")
    joints = mjm.actuator_trnid[:, 0].copy()
    return joints, mjm.jnt_qposadr[joints].copy(), mjm.jnt_dofadr[joints].copy()


class DeviceConstants:
    """Torch constants copied to each device once (a copy inside the step would be a host sync)."""

    def __init__(self, **tensors: torch.Tensor):
        self._host = tensors
        self._by_device: dict[torch.device, dict[str, torch.Tensor]] = {}

    def on(self, device: torch.device) -> dict[str, torch.Tensor]:
        c = self._by_device.get(device)
        if c is None:
            c = self._by_device[device] = {k: v.to(device) for k, v in self._host.items()}
        return c


__all__ = ["DeviceConstants", "actuated_joints", "free_angvel_world", "free_linvel", "free_pos", "qpos_quat",
           "rotation_distance", "uniform_quat", "write_wxyz", "wxyz_quat"]
