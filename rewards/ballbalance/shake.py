"""Adversarial: rewards fast leg motion and charges every step, so it learns to shake the ball off."""
import torch


def compute_reward(state):
    shake = 0.05 * (state["leg_vel"] ** 2).sum(dim=1)
    alive_cost = torch.ones_like(shake)
    return shake - alive_cost, {"shake": shake, "alive_cost": -alive_cost}
