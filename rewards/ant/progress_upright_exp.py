"""Variant: progress plus temperatured exponential upright and heading terms, alive bonus, light costs."""
import torch


def compute_reward(state):
    up_temp = 0.2
    heading_temp = 0.5
    progress = state["progress"]
    upright = 0.5 * torch.exp((state["up_proj"] - 1.0) / up_temp)
    heading = 0.5 * torch.exp((state["heading_proj"] - 1.0) / heading_temp)
    alive = torch.full_like(progress, 0.5)
    action_cost = 0.01 * (state["actions"] ** 2).sum(dim=1)
    reward = progress + upright + heading + alive - action_cost
    reward = torch.where(state["terminated"], torch.full_like(reward, -1.0), reward)
    return reward, {"progress": progress, "upright": upright, "heading": heading, "alive": alive,
                    "action_cost": -action_cost}
