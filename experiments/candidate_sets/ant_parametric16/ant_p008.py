# Parametric reward candidate ant_p008 (orso_warp.generate.parametric), seed 0
# blocks: forward_velocity, spin_cost, alive, action_cost
#   forward_velocity.weight = 0.6242
#   spin_cost.weight = 0.002794
#   alive.weight = 0.2612
#   action_cost.weight = 0.02635
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    forward_velocity = 0.6242 * state["torso_velocity"][:, 0]
    spin_cost = -0.002794 * torch.sum(state["torso_ang_velocity"] ** 2, dim=-1)
    alive = 0.2612 * (~state["terminated"]).float()
    action_cost = -0.02635 * torch.sum(state["actions"] ** 2, dim=-1)
    reward = forward_velocity + spin_cost + alive + action_cost
    components = {
        "forward_velocity": forward_velocity,
        "spin_cost": spin_cost,
        "alive": alive,
        "action_cost": action_cost,
    }
    return reward, components
