# Parametric reward candidate ant_p015 (orso_warp.generate.parametric), seed 0
# blocks: progress, upright_exp, heading, alive, termination, action_cost
#   progress.weight = 0.8777
#   upright_exp.weight = 0.3833
#   upright_exp.temperature = 0.6932
#   heading.weight = 0.2206
#   alive.weight = 1.473
#   termination.weight = 0.3531
#   action_cost.weight = 0.009928
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    progress = 0.8777 * state["progress"]
    upright_exp = 0.3833 * torch.exp((state["up_proj"] - 1.0) / 0.6932)
    heading = 0.2206 * state["heading_proj"]
    alive = 1.473 * (~state["terminated"]).float()
    termination = -0.3531 * state["terminated"].float()
    action_cost = -0.009928 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = progress + upright_exp + heading + alive + termination + action_cost
    components = {
        "progress": progress,
        "upright_exp": upright_exp,
        "heading": heading,
        "alive": alive,
        "termination": termination,
        "action_cost": action_cost,
    }
    return reward, components
