"""Weak: survival bonus alone; standing still is optimal."""
import torch


def compute_reward(state):
    alive = torch.where(state["terminated"], 0.0, 1.0)
    return alive, {"alive": alive}
