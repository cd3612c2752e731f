# Parametric reward candidate ant_p009 (orso_warp.generate.parametric), seed 0
# blocks: forward_velocity, upright_exp, joint_limit, alive, task_metric
#   forward_velocity.weight = 0.9925
#   upright_exp.weight = 0.1273
#   upright_exp.temperature = 0.2025
#   joint_limit.weight = 0.415
#   alive.weight = 1.261
#   task_metric.weight = 1.542
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    forward_velocity = 0.9925 * state["torso_velocity"][:, 0]
    upright_exp = 0.1273 * torch.exp((state["up_proj"] - 1.0) / 0.2025)
    joint_limit = -0.415 * (torch.abs(state["dof_pos_scaled"]) > 0.99).float().sum(dim=-1)
    alive = 1.261 * (~state["terminated"]).float()
    task_metric = 1.542 * state["task_metric"]
    reward = forward_velocity + upright_exp + joint_limit + alive + task_metric
    components = {
        "forward_velocity": forward_velocity,
        "upright_exp": upright_exp,
        "joint_limit": joint_limit,
        "alive": alive,
        "task_metric": task_metric,
    }
    return reward, components
