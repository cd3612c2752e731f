# Parametric reward candidate cartpole_p008 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright, alive, action_cost, task_metric
#   pole_upright.weight = 0.5281
#   alive.weight = 0.07255
#   action_cost.weight = 0.09473
#   task_metric.weight = 0.6592
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright = 0.5281 * (1.0 - state["pole_angle"] ** 2)
    alive = 0.07255 * (~state["terminated"]).float()
    action_cost = -0.09473 * torch.sum(state["actions"] ** 2, dim=-1)
    task_metric = 0.6592 * state["task_metric"]
    reward = pole_upright + alive + action_cost + task_metric
    components = {
        "pole_upright": pole_upright,
        "alive": alive,
        "action_cost": action_cost,
        "task_metric": task_metric,
    }
    return reward, components
