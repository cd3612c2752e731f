# Parametric reward candidate cartpole_p013 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright_exp, cart_position, cart_velocity, pole_velocity, termination, action_cost
#   pole_upright_exp.weight = 0.6722
#   pole_upright_exp.temperature = 0.272
#   cart_position.weight = 0.01011
#   cart_velocity.weight = 0.0442
#   pole_velocity.weight = 0.01139
#   termination.weight = 0.1466
#   action_cost.weight = 0.001729
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright_exp = 0.6722 * torch.exp(-state["pole_angle"] ** 2 / 0.272)
    cart_position = -0.01011 * state["cart_pos"] ** 2
    cart_velocity = -0.0442 * torch.abs(state["cart_vel"])
    pole_velocity = -0.01139 * torch.abs(state["pole_angvel"])
    termination = -0.1466 * state["terminated"].float()
    action_cost = -0.001729 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = pole_upright_exp + cart_position + cart_velocity + pole_velocity + termination + action_cost
    components = {
        "pole_upright_exp": pole_upright_exp,
        "cart_position": cart_position,
        "cart_velocity": cart_velocity,
        "pole_velocity": pole_velocity,
        "termination": termination,
        "action_cost": action_cost,
    }
    return reward, components
