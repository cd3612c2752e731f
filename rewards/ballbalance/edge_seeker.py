"""Adversarial: a sign error rewards the ball's distance from the centre, and every step costs 1, so it
learns to roll the ball off (a positive per-step reward would still pay for keeping it on)."""
import torch


def compute_reward(state):
    away = state["ball_dist"] / state["tray_radius"]
    alive_cost = torch.ones_like(away)
    return away - alive_cost, {"away": away, "alive_cost": -alive_cost}
