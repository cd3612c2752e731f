# Parametric reward candidate ant_p012 (orso_warp.generate.parametric), seed 0
# blocks: forward_velocity, heading, energy, joint_limit, alive, action_cost, task_metric
#   forward_velocity.weight = 0.6151
#   heading.weight = 0.2871
#   energy.weight = 0.0009421
#   joint_limit.weight = 0.9519
#   alive.weight = 0.08066
#   action_cost.weight = 0.001697
#   task_metric.weight = 1.377
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    forward_velocity = 0.6151 * state["torso_velocity"][:, 0]
    heading = 0.2871 * state["heading_proj"]
    energy = -0.0009421 * torch.sum(torch.abs(state["actions"] * state["dof_vel"]), dim=-1)
    joint_limit = -0.9519 * (torch.abs(state["dof_pos_scaled"]) > 0.99).float().sum(dim=-1)
    alive = 0.08066 * (~state["terminated"]).float()
    action_cost = -0.001697 * torch.sum(state["actions"] ** 2, dim=-1)
    task_metric = 1.377 * state["task_metric"]
    reward = forward_velocity + heading + energy + joint_limit + alive + action_cost + task_metric
    components = {
        "forward_velocity": forward_velocity,
        "heading": heading,
        "energy": energy,
        "joint_limit": joint_limit,
        "alive": alive,
        "action_cost": action_cost,
        "task_metric": task_metric,
    }
    return reward, components
