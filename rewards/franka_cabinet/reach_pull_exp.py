"""Variant: temperatured exponential reach term, the drawer opening, a grasp bonus while the fingers are
closed around the handle, and a success bonus."""
import torch


def compute_reward(state):
    reach_temp = 0.1
    d = torch.linalg.vector_norm(state["grasp_pos"] - state["handle_pos"], dim=1)
    reach = torch.exp(-d / reach_temp)
    handle_z = state["handle_pos"][:, 2]
    around = (state["lfinger_pos"][:, 2] > handle_z) & (state["rfinger_pos"][:, 2] < handle_z) & (d < 0.03)
    grasp = torch.where(around, 1.0, 0.0)
    pull = 10.0 * state["drawer_pos"]
    success = torch.where(state["drawer_pos"] > state["open_dist"], 5.0, 0.0)
    reward = reach + grasp + pull + success
    return reward, {"reach": reach, "grasp": grasp, "pull": pull, "success": success}
