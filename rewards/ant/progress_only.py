"""Variant: forward progress alone (the task metric as a dense reward), no shaping."""
import torch


def compute_reward(state):
    progress = state["progress"]
    return progress, {"progress": progress}
