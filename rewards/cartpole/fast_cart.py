"""Adversarial: rewards cart speed, which throws the pole off balance."""
import torch


def compute_reward(state):
    speed = state["cart_vel"].abs()
    return speed, {"speed": speed}
