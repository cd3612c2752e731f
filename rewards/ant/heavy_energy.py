"""Weak: progress drowned by a large energy penalty; moving is not worth it."""
import torch


def compute_reward(state):
    progress = state["progress"]
    energy = 1.0 * (state["actions"] * state["dof_vel"]).abs().sum(dim=1)
    reward = progress - energy
    return reward, {"progress": progress, "energy": -energy}
