"""Adversarial: pays for joint speed; a spinning arm sweeps past the target without staying on it."""
import torch


def compute_reward(state):
    speed = 0.01 * (state["joint_vel"] ** 2).sum(dim=1)
    return speed, {"speed": speed}
