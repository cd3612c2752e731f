"""Adversarial: pays for distance from the target, so it learns to point away."""
import torch


def compute_reward(state):
    distance = state["distance"]
    return distance, {"distance": distance}
