"""Adversarial: rewards a tilted pole and charges for every step alive, so it learns to drop it.

The -1 per step matters: a positive per-step reward (tilt alone) would still pay for staying alive,
and a policy would learn to hover near the failure angle, which is good at the task metric.
"""
import torch


def compute_reward(state):
    tilt = state["pole_angle"].abs()
    alive_cost = torch.ones_like(tilt)
    return tilt - alive_cost, {"tilt": tilt, "alive_cost": -alive_cost}
