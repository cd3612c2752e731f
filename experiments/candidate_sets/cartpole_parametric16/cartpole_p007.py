# Parametric reward candidate cartpole_p007 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright, cart_position, alive, action_cost
#   pole_upright.weight = 1.92
#   cart_position.weight = 0.273
#   alive.weight = 0.2929
#   action_cost.weight = 0.02846
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright = 1.92 * (1.0 - state["pole_angle"] ** 2)
    cart_position = -0.273 * state["cart_pos"] ** 2
    alive = 0.2929 * (~state["terminated"]).float()
    action_cost = -0.02846 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = pole_upright + cart_position + alive + action_cost
    components = {
        "pole_upright": pole_upright,
        "cart_position": cart_position,
        "alive": alive,
        "action_cost": action_cost,
    }
    return reward, components
