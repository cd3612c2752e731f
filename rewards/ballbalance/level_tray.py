"""Weak: keeps the tray level and still and ignores the ball; never positive, so nothing pays for
keeping the ball on (a level, still tray lets a rolling ball roll off)."""
import torch


def compute_reward(state):
    tilt = state["tray_normal"][:, 2] - 1.0
    motion = -0.1 * (state["leg_vel"] ** 2).sum(dim=1)
    return tilt + motion, {"tilt": tilt, "motion": motion}
