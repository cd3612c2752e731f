# Parametric reward candidate ant_p013 (orso_warp.generate.parametric), seed 0
# blocks: forward_velocity, upright, heading_exp, energy, joint_limit, action_cost
#   forward_velocity.weight = 0.9969
#   upright.weight = 0.056
#   heading_exp.weight = 0.1364
#   heading_exp.temperature = 0.3917
#   energy.weight = 0.0002631
#   joint_limit.weight = 0.02153
#   action_cost.weight = 0.01346
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    forward_velocity = 0.9969 * state["torso_velocity"][:, 0]
    upright = 0.056 * state["up_proj"]
    heading_exp = 0.1364 * torch.exp((state["heading_proj"] - 1.0) / 0.3917)
    energy = -0.0002631 * torch.sum(torch.abs(state["actions"] * state["dof_vel"]), dim=-1)
    joint_limit = -0.02153 * (torch.abs(state["dof_pos_scaled"]) > 0.99).float().sum(dim=-1)
    action_cost = -0.01346 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = forward_velocity + upright + heading_exp + energy + joint_limit + action_cost
    components = {
        "forward_velocity": forward_velocity,
        "upright": upright,
        "heading_exp": heading_exp,
        "energy": energy,
        "joint_limit": joint_limit,
        "action_cost": action_cost,
    }
    return reward, components
