"""Human-engineered in-hand reorientation reward (Isaac Gym's AllegroHand): position and rotation terms,
a small action cost, a large bonus for each goal reached."""
import torch


def compute_reward(state):
    dist_rew = -10.0 * state["goal_dist"]
    rot_rew = 1.0 / (state["rot_dist"].abs() + 0.1)
    action_penalty = -0.0002 * (state["actions"] ** 2).sum(dim=1)
    bonus = torch.where(state["goal_reached"], 250.0, 0.0)
    reward = dist_rew + rot_rew + action_penalty + bonus
    return reward, {"dist_rew": dist_rew, "rot_rew": rot_rew, "action_penalty": action_penalty, "bonus": bonus}
