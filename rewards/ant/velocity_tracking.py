"""Variant: world-frame x velocity (not potential-based), alive bonus, energy cost."""
import torch


def compute_reward(state):
    forward = state["torso_velocity"][:, 0]
    alive = torch.where(state["terminated"], 0.0, 1.0)
    energy = 0.02 * (state["actions"] * state["dof_vel"]).abs().sum(dim=1)
    reward = forward + alive - energy
    return reward, {"forward": forward, "alive": alive, "energy": -energy}
