"""Variant: temperatured exponential on the pole angle, a light centring term, -1 on failure."""
import torch


def compute_reward(state):
    angle_temp = 0.05
    upright = torch.exp(-state["pole_angle"] ** 2 / angle_temp)
    centre = -0.05 * state["cart_pos"] ** 2
    reward = torch.where(state["terminated"], torch.full_like(upright, -1.0), upright + centre)
    return reward, {"upright": upright, "centre": centre}
