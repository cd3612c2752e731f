# Parametric reward candidate ant_p005 (orso_warp.generate.parametric), seed 0
# blocks: progress, upright, joint_limit, alive, termination
#   progress.weight = 1.37
#   upright.weight = 0.06004
#   joint_limit.weight = 0.2284
#   alive.weight = 0.3723
#   termination.weight = 1.133
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    progress = 1.37 * state["progress"]
    upright = 0.06004 * state["up_proj"]
    joint_limit = -0.2284 * (torch.abs(state["dof_pos_scaled"]) > 0.99).float().sum(dim=-1)
    alive = 0.3723 * (~state["terminated"]).float()
    termination = -1.133 * state["terminated"].float()
    reward = progress + upright + joint_limit + alive + termination
    components = {
        "progress": progress,
        "upright": upright,
        "joint_limit": joint_limit,
        "alive": alive,
        "termination": termination,
    }
    return reward, components
