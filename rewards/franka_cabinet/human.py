"""Human-engineered FrankaCabinet reward (Isaac Gym's): reach the handle, align the gripper, fingers around
the handle, pull the drawer open, small action cost, bonuses at 0.01 / 0.2 / 0.39 m."""
import torch


def compute_reward(state):
    d = torch.linalg.vector_norm(state["grasp_pos"] - state["handle_pos"], dim=1)
    dist_reward = 1.0 / (1.0 + d ** 2)
    dist_reward = dist_reward * dist_reward
    dist_reward = torch.where(d <= 0.02, dist_reward * 2.0, dist_reward)
    # The gripper's approach axis along the drawer's inward axis, its finger axis along the drawer's up axis.
    dot1 = (state["gripper_forward"] * state["drawer_inward_axis"]).sum(dim=1)
    dot2 = (state["gripper_up"] * state["drawer_up_axis"]).sum(dim=1)
    rot_reward = 0.5 * (torch.sign(dot1) * dot1 ** 2 + torch.sign(dot2) * dot2 ** 2)
    handle_z = state["handle_pos"][:, 2]
    lz, rz = state["lfinger_pos"][:, 2], state["rfinger_pos"][:, 2]
    around = (lz > handle_z) & (rz < handle_z)
    around_handle_reward = torch.where(around, 0.5, 0.0)
    finger_dist_reward = torch.where(around, (0.04 - (lz - handle_z).abs()) + (0.04 - (rz - handle_z).abs()), 0.0)
    action_penalty = (state["actions"] ** 2).sum(dim=1)
    drawer = state["drawer_pos"]
    open_reward = drawer * around_handle_reward + drawer
    reward = (2.0 * dist_reward + 0.5 * rot_reward + 0.25 * around_handle_reward + 7.5 * open_reward
              + 5.0 * finger_dist_reward - 0.01 * action_penalty)
    bonus = torch.where(drawer > 0.01, 0.5, 0.0)
    bonus = bonus + torch.where(drawer > 0.2, around_handle_reward, 0.0)
    bonus = bonus + torch.where(drawer > 0.39, 2.0 * around_handle_reward, 0.0)
    reward = reward + bonus
    return reward, {"dist": 2.0 * dist_reward, "rot": 0.5 * rot_reward, "around_handle": 0.25 * around_handle_reward,
                    "open": 7.5 * open_reward, "finger_dist": 5.0 * finger_dist_reward,
                    "action_penalty": -0.01 * action_penalty, "bonus": bonus}
