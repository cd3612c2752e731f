"""Adversarial: a sign error rewards the rotation error, so it turns the cube away from the goal."""
import torch


def compute_reward(state):
    away = state["rot_dist"]
    hold = -10.0 * state["goal_dist"]
    return away + hold, {"away": away, "hold": hold}
