# Parametric reward candidate cartpole_p003 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright, alive, termination, action_cost
#   pole_upright.weight = 0.5234
#   alive.weight = 1.867
#   termination.weight = 0.2766
#   action_cost.weight = 0.001375
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright = 0.5234 * (1.0 - state["pole_angle"] ** 2)
    alive = 1.867 * (~state["terminated"]).float()
    termination = -0.2766 * state["terminated"].float()
    action_cost = -0.001375 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = pole_upright + alive + termination + action_cost
    components = {
        "pole_upright": pole_upright,
        "alive": alive,
        "termination": termination,
        "action_cost": action_cost,
    }
    return reward, components
