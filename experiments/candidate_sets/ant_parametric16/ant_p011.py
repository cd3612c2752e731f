# Parametric reward candidate ant_p011 (orso_warp.generate.parametric), seed 0
# blocks: forward_velocity, heading_exp, joint_limit, spin_cost, alive, termination, action_cost
#   forward_velocity.weight = 1.084
#   heading_exp.weight = 0.8519
#   heading_exp.temperature = 0.8316
#   joint_limit.weight = 0.6602
#   spin_cost.weight = 0.001213
#   alive.weight = 0.7927
#   termination.weight = 1.554
#   action_cost.weight = 0.02045
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    forward_velocity = 1.084 * state["torso_velocity"][:, 0]
    heading_exp = 0.8519 * torch.exp((state["heading_proj"] - 1.0) / 0.8316)
    joint_limit = -0.6602 * (torch.abs(state["dof_pos_scaled"]) > 0.99).float().sum(dim=-1)
    spin_cost = -0.001213 * torch.sum(state["torso_ang_velocity"] ** 2, dim=-1)
    alive = 0.7927 * (~state["terminated"]).float()
    termination = -1.554 * state["terminated"].float()
    action_cost = -0.02045 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = forward_velocity + heading_exp + joint_limit + spin_cost + alive + termination + action_cost
    components = {
        "forward_velocity": forward_velocity,
        "heading_exp": heading_exp,
        "joint_limit": joint_limit,
        "spin_cost": spin_cost,
        "alive": alive,
        "termination": termination,
        "action_cost": action_cost,
    }
    return reward, components
