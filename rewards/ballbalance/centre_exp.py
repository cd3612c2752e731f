"""Variant: temperatured exponential of the distance from the centre, a speed penalty and a fall penalty."""
import torch


def compute_reward(state):
    dist_temp = 0.05
    centre = torch.exp(-state["ball_dist"] / dist_temp)
    speed = 0.1 * torch.linalg.vector_norm(state["ball_vel_tray"][:, :2], dim=1)
    fall = torch.where(state["terminated"], -5.0, 0.0)
    reward = centre - speed + fall
    return reward, {"centre": centre, "speed": -speed, "fall": fall}
