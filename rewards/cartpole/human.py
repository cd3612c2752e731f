"""Human-engineered cart-pole reward (Isaac Gym's): stay upright, move little, -2 on failure."""
import torch


def compute_reward(state):
    upright = 1.0 - state["pole_angle"] ** 2
    cart_vel_cost = 0.01 * state["cart_vel"].abs()
    pole_vel_cost = 0.005 * state["pole_angvel"].abs()
    reward = upright - cart_vel_cost - pole_vel_cost
    reward = torch.where(state["terminated"], torch.full_like(reward, -2.0), reward)
    return reward, {"upright": upright, "cart_vel_cost": -cart_vel_cost, "pole_vel_cost": -pole_vel_cost}
