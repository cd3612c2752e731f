# Parametric reward candidate cartpole_p009 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright_exp, pole_velocity, termination
#   pole_upright_exp.weight = 0.7078
#   pole_upright_exp.temperature = 0.1562
#   pole_velocity.weight = 0.007667
#   termination.weight = 0.1982
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright_exp = 0.7078 * torch.exp(-state["pole_angle"] ** 2 / 0.1562)
    pole_velocity = -0.007667 * torch.abs(state["pole_angvel"])
    termination = -0.1982 * state["terminated"].float()
    reward = pole_upright_exp + pole_velocity + termination
    components = {
        "pole_upright_exp": pole_upright_exp,
        "pole_velocity": pole_velocity,
        "termination": termination,
    }
    return reward, components
