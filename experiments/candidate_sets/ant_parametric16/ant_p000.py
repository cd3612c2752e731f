# Parametric reward candidate ant_p000 (orso_warp.generate.parametric), seed 0
# blocks: forward_velocity, upright_exp, heading_exp, joint_limit, alive, action_cost
#   forward_velocity.weight = 1.375
#   upright_exp.weight = 0.7386
#   upright_exp.temperature = 0.388
#   heading_exp.weight = 0.2057
#   heading_exp.temperature = 0.06761
#   joint_limit.weight = 0.07385
#   alive.weight = 0.476
#   action_cost.weight = 0.06699
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    forward_velocity = 1.375 * state["torso_velocity"][:, 0]
    upright_exp = 0.7386 * torch.exp((state["up_proj"] - 1.0) / 0.388)
    heading_exp = 0.2057 * torch.exp((state["heading_proj"] - 1.0) / 0.06761)
    joint_limit = -0.07385 * (torch.abs(state["dof_pos_scaled"]) > 0.99).float().sum(dim=-1)
    alive = 0.476 * (~state["terminated"]).float()
    action_cost = -0.06699 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = forward_velocity + upright_exp + heading_exp + joint_limit + alive + action_cost
    components = {
        "forward_velocity": forward_velocity,
        "upright_exp": upright_exp,
        "heading_exp": heading_exp,
        "joint_limit": joint_limit,
        "alive": alive,
        "action_cost": action_cost,
    }
    return reward, components
