"""Human-engineered BallBalance reward (Isaac Gym's): 1/(1 + distance to the tray centre) x 1/(1 + ball speed)."""
import torch


def compute_reward(state):
    rest = state["ball_pos_tray"].clone()
    rest[:, 2] = rest[:, 2] - state["ball_radius"]  # 0 when resting on the top face
    dist = torch.linalg.vector_norm(rest, dim=1)
    speed = torch.linalg.vector_norm(state["ball_vel"], dim=1)
    pos_reward = 1.0 / (1.0 + dist)
    speed_reward = 1.0 / (1.0 + speed)
    reward = pos_reward * speed_reward
    return reward, {"pos_reward": pos_reward, "speed_reward": speed_reward}
