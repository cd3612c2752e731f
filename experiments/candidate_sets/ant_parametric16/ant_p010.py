# Parametric reward candidate ant_p010 (orso_warp.generate.parametric), seed 0
# blocks: progress, heading, energy, joint_limit, spin_cost
#   progress.weight = 1.162
#   heading.weight = 0.09062
#   energy.weight = 0.000655
#   joint_limit.weight = 0.2383
#   spin_cost.weight = 0.002314
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    progress = 1.162 * state["progress"]
    heading = 0.09062 * state["heading_proj"]
    energy = -0.000655 * torch.sum(torch.abs(state["actions"] * state["dof_vel"]), dim=-1)
    joint_limit = -0.2383 * (torch.abs(state["dof_pos_scaled"]) > 0.99).float().sum(dim=-1)
    spin_cost = -0.002314 * torch.sum(state["torso_ang_velocity"] ** 2, dim=-1)
    reward = progress + heading + energy + joint_limit + spin_cost
    components = {
        "progress": progress,
        "heading": heading,
        "energy": energy,
        "joint_limit": joint_limit,
        "spin_cost": spin_cost,
    }
    return reward, components
