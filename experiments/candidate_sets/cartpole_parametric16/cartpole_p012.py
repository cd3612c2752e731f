# Parametric reward candidate cartpole_p012 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright, cart_position, cart_velocity, pole_velocity, action_cost
#   pole_upright.weight = 0.6222
#   cart_position.weight = 0.1135
#   cart_velocity.weight = 0.00943
#   pole_velocity.weight = 0.01327
#   action_cost.weight = 0.03243
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright = 0.6222 * (1.0 - state["pole_angle"] ** 2)
    cart_position = -0.1135 * state["cart_pos"] ** 2
    cart_velocity = -0.00943 * torch.abs(state["cart_vel"])
    pole_velocity = -0.01327 * torch.abs(state["pole_angvel"])
    action_cost = -0.03243 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = pole_upright + cart_position + cart_velocity + pole_velocity + action_cost
    components = {
        "pole_upright": pole_upright,
        "cart_position": cart_position,
        "cart_velocity": cart_velocity,
        "pole_velocity": pole_velocity,
        "action_cost": action_cost,
    }
    return reward, components
