# Parametric reward candidate cartpole_p002 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright_exp, cart_position, pole_velocity, alive, action_cost
#   pole_upright_exp.weight = 1.682
#   pole_upright_exp.temperature = 0.9907
#   cart_position.weight = 0.09519
#   pole_velocity.weight = 0.004008
#   alive.weight = 0.1463
#   action_cost.weight = 0.001777
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright_exp = 1.682 * torch.exp(-state["pole_angle"] ** 2 / 0.9907)
    cart_position = -0.09519 * state["cart_pos"] ** 2
    pole_velocity = -0.004008 * torch.abs(state["pole_angvel"])
    alive = 0.1463 * (~state["terminated"]).float()
    action_cost = -0.001777 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = pole_upright_exp + cart_position + pole_velocity + alive + action_cost
    components = {
        "pole_upright_exp": pole_upright_exp,
        "cart_position": cart_position,
        "pole_velocity": pole_velocity,
        "alive": alive,
        "action_cost": action_cost,
    }
    return reward, components
