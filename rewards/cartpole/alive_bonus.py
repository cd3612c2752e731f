"""Variant: a constant bonus for every step the pole is still up (the sparse signal, densified)."""
import torch


def compute_reward(state):
    alive = torch.where(state["terminated"], 0.0, 1.0)
    return alive, {"alive": alive}
