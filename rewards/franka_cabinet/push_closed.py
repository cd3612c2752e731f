"""Adversarial: a sign error rewards a closed drawer and pushing on it, so it learns to keep it shut."""
import torch


def compute_reward(state):
    d = torch.linalg.vector_norm(state["grasp_pos"] - state["handle_pos"], dim=1)
    reach = 1.0 / (1.0 + 10.0 * d)
    closed = -10.0 * state["drawer_pos"]
    push = 0.5 * state["drawer_vel"].clamp(max=0.0).abs()
    return reach + closed + push, {"reach": reach, "closed": closed, "push": push}
