"""Adversarial: rewards a tilted pole, so it learns to drop it."""
import torch


def compute_reward(state):
    tilt = state["pole_angle"].abs()
    return tilt, {"tilt": tilt}
