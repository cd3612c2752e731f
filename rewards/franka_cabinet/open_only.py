"""Variant: the drawer's opening alone (dense, but with no reaching or grasping guidance)."""
import torch


def compute_reward(state):
    pull = 10.0 * state["drawer_pos"]
    return pull, {"pull": pull}
