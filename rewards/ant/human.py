"""Human-engineered ant reward (Isaac Gym's Ant): progress, alive, upright, heading, action/energy/limit costs."""
import torch


def compute_reward(state):
    progress = state["progress"]
    alive = torch.full_like(progress, 0.5)
    upright = torch.where(state["up_proj"] > 0.93, 0.1, 0.0)
    heading = torch.where(state["heading_proj"] > 0.8, 0.5, 0.5 * state["heading_proj"] / 0.8)
    action_cost = 0.005 * (state["actions"] ** 2).sum(dim=1)
    energy_cost = 0.01 * (state["actions"] * state["dof_vel"]).abs().sum(dim=1)
    limit_cost = 0.1 * (state["dof_pos_scaled"].abs() > 0.99).float().sum(dim=1)
    reward = progress + alive + upright + heading - action_cost - energy_cost - limit_cost
    reward = torch.where(state["terminated"], torch.full_like(reward, -2.0), reward)
    return reward, {
        "progress": progress,
        "alive": alive,
        "upright": upright,
        "heading": heading,
        "action_cost": -action_cost,
        "energy_cost": -energy_cost,
        "limit_cost": -limit_cost,
    }
