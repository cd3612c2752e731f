# Parametric reward candidate cartpole_p014 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright_exp, cart_position, cart_velocity, alive, action_cost
#   pole_upright_exp.weight = 1.029
#   pole_upright_exp.temperature = 0.2002
#   cart_position.weight = 0.04944
#   cart_velocity.weight = 0.05543
#   alive.weight = 0.1396
#   action_cost.weight = 0.001089
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright_exp = 1.029 * torch.exp(-state["pole_angle"] ** 2 / 0.2002)
    cart_position = -0.04944 * state["cart_pos"] ** 2
    cart_velocity = -0.05543 * torch.abs(state["cart_vel"])
    alive = 0.1396 * (~state["terminated"]).float()
    action_cost = -0.001089 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = pole_upright_exp + cart_position + cart_velocity + alive + action_cost
    components = {
        "pole_upright_exp": pole_upright_exp,
        "cart_position": cart_position,
        "cart_velocity": cart_velocity,
        "alive": alive,
        "action_cost": action_cost,
    }
    return reward, components
