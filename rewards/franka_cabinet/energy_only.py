"""Weak: a joint speed and action cost alone; keeping still is optimal."""
import torch


def compute_reward(state):
    speed = -0.01 * (state["dof_vel"] ** 2).sum(dim=1)
    action = -0.01 * (state["actions"] ** 2).sum(dim=1)
    return speed + action, {"speed": speed, "action": action}
