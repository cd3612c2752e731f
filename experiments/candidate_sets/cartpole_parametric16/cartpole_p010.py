# Parametric reward candidate cartpole_p010 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright_exp, alive, action_cost
#   pole_upright_exp.weight = 0.5579
#   pole_upright_exp.temperature = 0.3006
#   alive.weight = 0.3724
#   action_cost.weight = 0.001861
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright_exp = 0.5579 * torch.exp(-state["pole_angle"] ** 2 / 0.3006)
    alive = 0.3724 * (~state["terminated"]).float()
    action_cost = -0.001861 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = pole_upright_exp + alive + action_cost
    components = {
        "pole_upright_exp": pole_upright_exp,
        "alive": alive,
        "action_cost": action_cost,
    }
    return reward, components
