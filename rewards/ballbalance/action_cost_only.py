"""Weak: an action cost alone; doing nothing is optimal and says nothing about the ball."""
import torch


def compute_reward(state):
    cost = -(state["actions"] ** 2).sum(dim=1)
    return cost, {"action_cost": cost}
