"""Weak: keep the cube in the hand and still, ignoring the goal orientation."""
import torch


def compute_reward(state):
    hold = -10.0 * state["goal_dist"]
    still = -0.1 * torch.linalg.vector_norm(state["object_angvel"], dim=1)
    return hold + still, {"hold": hold, "still": still}
