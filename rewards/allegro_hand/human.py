"""Human-engineered in-hand reorientation reward (Isaac Gym's AllegroHand/ShadowHand): position and
rotation terms, a small action cost, a large bonus for each goal reached; times 0.01, the reward scale
Isaac Gym trains it with (its PPO's reward_shaper scale_value)."""
import torch


def compute_reward(state):
    scale = 0.01
    dist_rew = -10.0 * scale * state["goal_dist"]
    rot_rew = scale / (state["rot_dist"].abs() + 0.1)
    action_penalty = -0.0002 * scale * (state["actions"] ** 2).sum(dim=1)
    bonus = torch.where(state["goal_reached"], 250.0 * scale, 0.0)
    reward = dist_rew + rot_rew + action_penalty + bonus
    return reward, {"dist_rew": dist_rew, "rot_rew": rot_rew, "action_penalty": action_penalty, "bonus": bonus}
