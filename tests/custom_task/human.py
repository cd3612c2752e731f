"""Human reward for the test pendulum: stay upright, move slowly, -1 on falling."""
import torch


def compute_reward(state):
    upright = torch.cos(state["angle"])
    vel_cost = 0.01 * state["angvel"] ** 2
    action_cost = 0.001 * (state["actions"] ** 2).sum(dim=1)
    reward = upright - vel_cost - action_cost
    reward = torch.where(state["terminated"], torch.full_like(reward, -1.0), reward)
    return reward, {"upright": upright, "vel_cost": -vel_cost, "action_cost": -action_cost}
