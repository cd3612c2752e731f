"""Variant: temperatured exponential of the rotation error, a keep-it-in-hand term, a drop penalty and a
moderate success bonus."""
import torch


def compute_reward(state):
    rot_temp = 0.5
    rot = torch.exp(-state["rot_dist"] / rot_temp)
    hold = -5.0 * state["goal_dist"]
    bonus = torch.where(state["goal_reached"], 50.0, 0.0)
    drop = torch.where(state["terminated"], -20.0, 0.0)
    reward = rot + hold + bonus + drop
    return reward, {"rot": rot, "hold": hold, "bonus": bonus, "drop": drop}
