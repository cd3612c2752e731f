"""Variant: a survival bonus with a fall penalty (the task metric, shaped only at the failure)."""
import torch


def compute_reward(state):
    alive = torch.ones_like(state["ball_dist"])
    fall = torch.where(state["terminated"], -10.0, 0.0)
    return alive + fall, {"alive": alive, "fall": fall}
