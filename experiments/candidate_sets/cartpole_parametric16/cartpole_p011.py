# Parametric reward candidate cartpole_p011 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright_exp, cart_position, action_cost
#   pole_upright_exp.weight = 0.8881
#   pole_upright_exp.temperature = 0.2003
#   cart_position.weight = 0.01007
#   action_cost.weight = 0.002424
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright_exp = 0.8881 * torch.exp(-state["pole_angle"] ** 2 / 0.2003)
    cart_position = -0.01007 * state["cart_pos"] ** 2
    action_cost = -0.002424 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = pole_upright_exp + cart_position + action_cost
    components = {
        "pole_upright_exp": pole_upright_exp,
        "cart_position": cart_position,
        "action_cost": action_cost,
    }
    return reward, components
