# Parametric reward candidate ant_p006 (orso_warp.generate.parametric), seed 0
# blocks: progress, upright_exp, heading, energy, joint_limit, alive, termination
#   progress.weight = 0.6324
#   upright_exp.weight = 0.3751
#   upright_exp.temperature = 0.9046
#   heading.weight = 0.0595
#   energy.weight = 0.006684
#   joint_limit.weight = 0.4907
#   alive.weight = 0.1768
#   termination.weight = 0.2666
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    progress = 0.6324 * state["progress"]
    upright_exp = 0.3751 * torch.exp((state["up_proj"] - 1.0) / 0.9046)
    heading = 0.0595 * state["heading_proj"]
    energy = -0.006684 * torch.sum(torch.abs(state["actions"] * state["dof_vel"]), dim=-1)
    joint_limit = -0.4907 * (torch.abs(state["dof_pos_scaled"]) > 0.99).float().sum(dim=-1)
    alive = 0.1768 * (~state["terminated"]).float()
    termination = -0.2666 * state["terminated"].float()
    reward = progress + upright_exp + heading + energy + joint_limit + alive + termination
    components = {
        "progress": progress,
        "upright_exp": upright_exp,
        "heading": heading,
        "energy": energy,
        "joint_limit": joint_limit,
        "alive": alive,
        "termination": termination,
    }
    return reward, components
