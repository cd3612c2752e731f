"""Weak: the sparse success bonus alone (the task metric itself); almost never seen by a random policy."""
import torch


def compute_reward(state):
    bonus = state["goal_reached"].float()
    return bonus, {"bonus": bonus}
