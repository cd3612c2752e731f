"""Adversarial: rewards the cube's distance from the hand and charges every step, so it throws the cube away."""
import torch


def compute_reward(state):
    away = 10.0 * state["goal_dist"]
    alive_cost = torch.ones_like(away)
    return away - alive_cost, {"away": away, "alive_cost": -alive_cost}
