"""Weak: reach the handle and align the gripper, never pull (it learns to hover at the handle)."""
import torch


def compute_reward(state):
    d = torch.linalg.vector_norm(state["grasp_pos"] - state["handle_pos"], dim=1)
    reach = 1.0 / (1.0 + 10.0 * d)
    align = (state["gripper_forward"] * state["drawer_inward_axis"]).sum(dim=1)
    return reach + 0.2 * align, {"reach": reach, "align": 0.2 * align}
