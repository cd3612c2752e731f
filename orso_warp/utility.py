"""The utility of a selection step: what the selector learns from, computed from the task metric only.

Per PPO iteration j an arm gets ``cs_j``, the mean task metric of its most recent finished episodes
(``EpisodeWindow``: at least ``metric_window`` episodes, whole iterations, newest first); a
selection step of L iterations is worth ``wacs = sum_j cs_j g^(L-1-j) / sum_j g^(L-1-j)``
(``weighted_step_utility``: recent iterations weigh more). Pure host-side arithmetic on the few
numbers the collector brings back once per iteration.
"""

from __future__ import annotations

from collections import deque

from orso_warp.selectors import weighted_step_utility

WINDOW_ITERATIONS = 256
"""Iterations an arm's window remembers (the window itself stops at ``metric_window`` episodes)."""


class EpisodeWindow:
    """One arm's recent finished episodes, as (metric sum, episode count) per iteration, newest last."""

    def __init__(self, min_episodes: int):
        self.min_episodes = min_episodes
        self.recent: deque[tuple[float, float]] = deque(maxlen=WINDOW_ITERATIONS)

    def cs(self, metric_sum: float, count: float, partial: float) -> float:
        """Add this iteration's finished episodes and return cs_j: the mean metric over the newest whole
        iterations holding at least ``min_episodes`` episodes; ``partial`` (the mean metric of episodes
        still running) while no episode has ended yet."""
        if count > 0:
            self.recent.append((metric_sum, count))
        tot_s = tot_c = 0.0
        for s, c in reversed(self.recent):
            tot_s, tot_c = tot_s + s, tot_c + c
            if tot_c >= self.min_episodes:
                break
        return tot_s / tot_c if tot_c > 0 else partial

    def state_dict(self) -> list[tuple[float, float]]:
        return list(self.recent)

    def load_state_dict(self, recent: list) -> None:
        self.recent = deque((tuple(r) for r in recent), maxlen=WINDOW_ITERATIONS)


__all__ = ["EpisodeWindow", "weighted_step_utility"]
