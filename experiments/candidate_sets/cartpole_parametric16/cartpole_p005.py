# Parametric reward candidate cartpole_p005 (orso_warp.generate.parametric), seed 0
# blocks: pole_upright, alive
#   pole_upright.weight = 1.952
#   alive.weight = 0.1869
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    pole_upright = 1.952 * (1.0 - state["pole_angle"] ** 2)
    alive = 0.1869 * (~state["terminated"]).float()
    reward = pole_upright + alive
    components = {
        "pole_upright": pole_upright,
        "alive": alive,
    }
    return reward, components
