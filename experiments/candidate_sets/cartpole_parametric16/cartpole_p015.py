# Parametric reward candidate cartpole_p015 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright_exp, termination
#   pole_upright_exp.weight = 1.214
#   pole_upright_exp.temperature = 0.05558
#   termination.weight = 0.8202
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright_exp = 1.214 * torch.exp(-state["pole_angle"] ** 2 / 0.05558)
    termination = -0.8202 * state["terminated"].float()
    reward = pole_upright_exp + termination
    components = {
        "pole_upright_exp": pole_upright_exp,
        "termination": termination,
    }
    return reward, components
