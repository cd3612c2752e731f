"""Human reward (gymnasium's Reacher): minus the distance, minus a small action cost."""
import torch


def compute_reward(state):
    distance = -state["distance"]
    action_cost = -0.1 * (state["actions"] ** 2).sum(dim=1)
    return distance + action_cost, {"distance": distance, "action_cost": action_cost}
