"""Variant: rotation term plus fingertips kept close to the cube (shaping for contact), success bonus."""
import torch


def compute_reward(state):
    rot = 1.0 / (state["rot_dist"] + 0.2)
    tips = state["fingertip_pos"] - state["object_pos"][:, None, :]
    reach = -2.0 * torch.linalg.vector_norm(tips, dim=2).mean(dim=1)
    bonus = torch.where(state["goal_reached"], 100.0, 0.0)
    hold = -10.0 * state["goal_dist"]
    reward = rot + reach + bonus + hold
    return reward, {"rot": rot, "reach": reach, "bonus": bonus, "hold": hold}
