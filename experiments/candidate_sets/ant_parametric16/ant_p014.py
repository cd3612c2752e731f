# Parametric reward candidate ant_p014 (orso_warp.generate.parametric), seed 0
# blocks: progress, upright, heading, energy, joint_limit, alive, action_cost
#   progress.weight = 0.6299
#   upright.weight = 0.08886
#   heading.weight = 0.07057
#   energy.weight = 0.01654
#   joint_limit.weight = 0.5078
#   alive.weight = 0.05536
#   action_cost.weight = 0.01126
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    progress = 0.6299 * state["progress"]
    upright = 0.08886 * state["up_proj"]
    heading = 0.07057 * state["heading_proj"]
    energy = -0.01654 * torch.sum(torch.abs(state["actions"] * state["dof_vel"]), dim=-1)
    joint_limit = -0.5078 * (torch.abs(state["dof_pos_scaled"]) > 0.99).float().sum(dim=-1)
    alive = 0.05536 * (~state["terminated"]).float()
    action_cost = -0.01126 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = progress + upright + heading + energy + joint_limit + alive + action_cost
    components = {
        "progress": progress,
        "upright": upright,
        "heading": heading,
        "energy": energy,
        "joint_limit": joint_limit,
        "alive": alive,
        "action_cost": action_cost,
    }
    return reward, components
