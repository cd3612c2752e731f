# Parametric reward candidate ant_p001 (orso_warp.generate.parametric), seed 0
# blocks: forward_velocity, upright_exp, heading, energy, alive, action_cost
#   forward_velocity.weight = 0.5456
#   upright_exp.weight = 0.7799
#   upright_exp.temperature = 0.09714
#   heading.weight = 0.5548
#   energy.weight = 0.0002424
#   alive.weight = 0.3706
#   action_cost.weight = 0.001522
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    forward_velocity = 0.5456 * state["torso_velocity"][:, 0]
    upright_exp = 0.7799 * torch.exp((state["up_proj"] - 1.0) / 0.09714)
    heading = 0.5548 * state["heading_proj"]
    energy = -0.0002424 * torch.sum(torch.abs(state["actions"] * state["dof_vel"]), dim=-1)
    alive = 0.3706 * (~state["terminated"]).float()
    action_cost = -0.001522 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = forward_velocity + upright_exp + heading + energy + alive + action_cost
    components = {
        "forward_velocity": forward_velocity,
        "upright_exp": upright_exp,
        "heading": heading,
        "energy": energy,
        "alive": alive,
        "action_cost": action_cost,
    }
    return reward, components
