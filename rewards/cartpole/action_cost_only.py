"""Weak: only penalises effort; the best policy under it does nothing."""
import torch


def compute_reward(state):
    effort = -(state["actions"] ** 2).sum(dim=1)
    return effort, {"effort": effort}
