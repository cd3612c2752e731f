"""Weak: only penalises effort; the best policy under it does nothing."""
import torch


def compute_reward(state):
    action_cost = -(state["actions"] ** 2).sum(dim=1)
    return action_cost, {"action_cost": action_cost}
