# Parametric reward candidate cartpole_p004 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright, action_cost
#   pole_upright.weight = 1.035
#   action_cost.weight = 0.01106
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright = 1.035 * (1.0 - state["pole_angle"] ** 2)
    action_cost = -0.01106 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = pole_upright + action_cost
    components = {
        "pole_upright": pole_upright,
        "action_cost": action_cost,
    }
    return reward, components
