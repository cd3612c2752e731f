"""Weak: keeps the cart near the centre, says nothing about the pole."""
import torch


def compute_reward(state):
    centre = -state["cart_pos"] ** 2
    return centre, {"centre": centre}
