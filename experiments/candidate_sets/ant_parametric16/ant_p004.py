# Parametric reward candidate ant_p004 (orso_warp.generate.parametric), seed 0
# blocks: forward_velocity, upright_exp, heading_exp, energy, termination, action_cost
#   forward_velocity.weight = 0.6333
#   upright_exp.weight = 0.1792
#   upright_exp.temperature = 0.06024
#   heading_exp.weight = 0.5222
#   heading_exp.temperature = 0.6483
#   energy.weight = 0.0003895
#   termination.weight = 2.445
#   action_cost.weight = 0.01855
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    forward_velocity = 0.6333 * state["torso_velocity"][:, 0]
    upright_exp = 0.1792 * torch.exp((state["up_proj"] - 1.0) / 0.06024)
    heading_exp = 0.5222 * torch.exp((state["heading_proj"] - 1.0) / 0.6483)
    energy = -0.0003895 * torch.sum(torch.abs(state["actions"] * state["dof_vel"]), dim=-1)
    termination = -2.445 * state["terminated"].float()
    action_cost = -0.01855 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = forward_velocity + upright_exp + heading_exp + energy + termination + action_cost
    components = {
        "forward_velocity": forward_velocity,
        "upright_exp": upright_exp,
        "heading_exp": heading_exp,
        "energy": energy,
        "termination": termination,
        "action_cost": action_cost,
    }
    return reward, components
