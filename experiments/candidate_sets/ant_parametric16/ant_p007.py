# Parametric reward candidate ant_p007 (orso_warp.generate.parametric), seed 0
# blocks: forward_velocity, heading_exp, alive, action_cost
#   forward_velocity.weight = 0.5579
#   heading_exp.weight = 0.4576
#   heading_exp.temperature = 0.2554
#   alive.weight = 0.08222
#   action_cost.weight = 0.03345
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    forward_velocity = 0.5579 * state["torso_velocity"][:, 0]
    heading_exp = 0.4576 * torch.exp((state["heading_proj"] - 1.0) / 0.2554)
    alive = 0.08222 * (~state["terminated"]).float()
    action_cost = -0.03345 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = forward_velocity + heading_exp + alive + action_cost
    components = {
        "forward_velocity": forward_velocity,
        "heading_exp": heading_exp,
        "alive": alive,
        "action_cost": action_cost,
    }
    return reward, components
