# Parametric reward candidate cartpole_p006 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright, cart_position, pole_velocity, alive, termination, action_cost
#   pole_upright.weight = 0.6125
#   cart_position.weight = 0.2485
#   pole_velocity.weight = 0.001232
#   alive.weight = 0.4153
#   termination.weight = 3.516
#   action_cost.weight = 0.01171
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright = 0.6125 * (1.0 - state["pole_angle"] ** 2)
    cart_position = -0.2485 * state["cart_pos"] ** 2
    pole_velocity = -0.001232 * torch.abs(state["pole_angvel"])
    alive = 0.4153 * (~state["terminated"]).float()
    termination = -3.516 * state["terminated"].float()
    action_cost = -0.01171 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = pole_upright + cart_position + pole_velocity + alive + termination + action_cost
    components = {
        "pole_upright": pole_upright,
        "cart_position": cart_position,
        "pole_velocity": pole_velocity,
        "alive": alive,
        "termination": termination,
        "action_cost": action_cost,
    }
    return reward, components
