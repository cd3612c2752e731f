"""The utility of a selection step: what the selector learns from, computed from the task metric only.

Per PPO iteration j an arm gets ``cs_j`` from ``MetricWindow``, by the task's metric reduction:

- ``"mean"`` (the metric is a per-step quantity averaged over the episode, e.g. ant/humanoid speed
  toward the target, m/s): cs_j = the mean per-step metric over *every* stable control step the
  arm's worlds took in iteration j, finished episodes or not. Each step counts once, so episode
  length cannot game it: a 30-step lunge-and-fall and the restart after it weigh 30 steps plus the
  restart's, not "one episode" like a 1000-step run.
- ``"sum"`` (the metric is an episode total, e.g. cartpole's control steps upright): cs_j = the mean
  episode metric over the arm's most recent finished episodes, newest whole iterations first until at
  least ``min_episodes`` episodes, but never from episodes that ended more than ``max_age`` of the
  arm's own iterations ago (default: one longest episode, so a window always reaches the latest
  time-outs). With no finished episode in that age, cs_j is NaN: the selector counts the compute and
  learns nothing (an explicit "unknown", never a stale or partial value).

A selection step of L iterations is worth ``wacs = sum_j cs_j g^(L-1-j) / sum_j g^(L-1-j)`` over its
finite cs_j (``weighted_step_utility``: recent iterations weigh more). Pure host-side arithmetic on
the few numbers the collector brings back once per iteration.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Literal

from orso_warp.collector import ArmIteration
from orso_warp.selectors import weighted_step_utility


class MetricWindow:
    """One arm's cs_j (see the module docstring); remembers the last ``max_age`` iterations."""

    def __init__(self, reduction: Literal["mean", "sum"], min_episodes: int, max_age: int):
        if reduction not in ("mean", "sum") or min_episodes < 1 or max_age < 1:
            raise ValueError(f"bad metric window: reduction {reduction!r}, min_episodes {min_episodes}, "
                             f"max_age {max_age}")
        self.reduction = reduction
        self.min_episodes = min_episodes
        self.max_age = max_age
        self.recent: deque[tuple[float, float]] = deque(maxlen=max_age)
        """(episode metric sum, episodes) of each of the arm's last iterations, newest last."""

    def cs(self, it: ArmIteration) -> float:
        """Add one iteration of the arm and return its cs_j (NaN when the metric is unknown)."""
        self.recent.append((it.metric_sum, it.episodes))
        if self.reduction == "mean":
            return it.step_metric_sum / it.steps if it.steps > 0 else math.nan
        tot_s = tot_c = 0.0
        for s, c in reversed(self.recent):
            tot_s, tot_c = tot_s + s, tot_c + c
            if tot_c >= self.min_episodes:
                break
        return tot_s / tot_c if tot_c > 0 else math.nan

    def state_dict(self) -> list[tuple[float, float]]:
        return list(self.recent)

    def load_state_dict(self, recent: list) -> None:
        self.recent = deque((tuple(r) for r in recent), maxlen=self.max_age)


__all__ = ["MetricWindow", "weighted_step_utility"]
