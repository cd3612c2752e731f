# Parametric reward candidate ant_p003 (orso_warp.generate.parametric), seed 0
# blocks: forward_velocity, upright, energy, action_cost
#   forward_velocity.weight = 1.035
#   upright.weight = 0.2387
#   energy.weight = 0.0004321
#   action_cost.weight = 0.002694
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    forward_velocity = 1.035 * state["torso_velocity"][:, 0]
    upright = 0.2387 * state["up_proj"]
    energy = -0.0004321 * torch.sum(torch.abs(state["actions"] * state["dof_vel"]), dim=-1)
    action_cost = -0.002694 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = forward_velocity + upright + energy + action_cost
    components = {
        "forward_velocity": forward_velocity,
        "upright": upright,
        "energy": energy,
        "action_cost": action_cost,
    }
    return reward, components
