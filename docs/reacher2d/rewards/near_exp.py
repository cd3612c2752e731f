"""Variant: an exponential in the distance (1 on the target, ~0 beyond 10 cm), a small velocity cost."""
import torch


def compute_reward(state):
    near = torch.exp(-state["distance"] / 0.03)
    vel_cost = -0.001 * (state["joint_vel"] ** 2).sum(dim=1)
    return near + vel_cost, {"near": near, "vel_cost": vel_cost}
