# Parametric reward candidate ant_p002 (orso_warp.generate.parametric), seed 0
# blocks: forward_velocity, upright_exp, action_cost, task_metric
#   forward_velocity.weight = 0.776
#   upright_exp.weight = 0.1033
#   upright_exp.temperature = 0.08673
#   action_cost.weight = 0.04395
#   task_metric.weight = 0.5234
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    forward_velocity = 0.776 * state["torso_velocity"][:, 0]
    upright_exp = 0.1033 * torch.exp((state["up_proj"] - 1.0) / 0.08673)
    action_cost = -0.04395 * torch.sum(state["actions"] ** 2, dim=-1)
    task_metric = 0.5234 * state["task_metric"]
    reward = forward_velocity + upright_exp + action_cost + task_metric
    components = {
        "forward_velocity": forward_velocity,
        "upright_exp": upright_exp,
        "action_cost": action_cost,
        "task_metric": task_metric,
    }
    return reward, components
