# Parametric reward candidate cartpole_p001 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright_exp, cart_position, cart_velocity, action_cost, task_metric
#   pole_upright_exp.weight = 0.569
#   pole_upright_exp.temperature = 0.4788
#   cart_position.weight = 0.2633
#   cart_velocity.weight = 0.03716
#   action_cost.weight = 0.0178
#   task_metric.weight = 1.168
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright_exp = 0.569 * torch.exp(-state["pole_angle"] ** 2 / 0.4788)
    cart_position = -0.2633 * state["cart_pos"] ** 2
    cart_velocity = -0.03716 * torch.abs(state["cart_vel"])
    action_cost = -0.0178 * torch.sum(state["actions"] ** 2, dim=-1)
    task_metric = 1.168 * state["task_metric"]
    reward = pole_upright_exp + cart_position + cart_velocity + action_cost + task_metric
    components = {
        "pole_upright_exp": pole_upright_exp,
        "cart_position": cart_position,
        "cart_velocity": cart_velocity,
        "action_cost": action_cost,
        "task_metric": task_metric,
    }
    return reward, components
