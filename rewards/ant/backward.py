"""Adversarial: a sign error in the progress term rewards running backward."""
import torch


def compute_reward(state):
    progress = -state["progress"]
    alive = torch.full_like(progress, 0.5)
    return progress + alive, {"progress": progress, "alive": alive}
