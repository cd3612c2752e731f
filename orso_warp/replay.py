"""Selectors replayed offline on recorded learning curves (``curves.py``), with the real loop's rules.

A replay is an ORSO run in ``single`` mode (the paper's) on the curves instead of the simulator: the
budget is B x n_iters PPO iterations over all arms, a selection step is N = max(1, n_iters // 100)
iterations of the chosen arm, which continues its own curve from where it stopped; the step utility is
``weighted_step_utility`` of the step's cs_j (the loop's wacs); the selector is the loop's own
(``make_selector``, the same constants and seeds). Seconds per hundred runs on a CPU.

What a replay reports after every step is the *task score* of the arm that a best-arm rule picks: the
mean of that arm's cs_j over its last ``EVAL_WINDOW`` trained iterations (its current policy's task
metric, what the loop's final evaluation measures). Rules (``RULES``): ``"eval"`` (the arm whose current
policy scores best: the default), ``"paper"`` (the arm with the highest single-step utility, the
authors' rule), ``"mean"`` (the highest running mean of step utilities, the selector's estimate).
An arm trained past the end of its curve (possible when one arm takes most of a budget B > 1) is
held at its final score: the curves end at n_iters.

Naive selection (Eureka's) trains the candidates one after the other for n_iters each, in an order
drawn per replay seed, and keeps the one with the highest utility seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orso_warp.selectors import make_selector, weighted_step_utility

EVAL_WINDOW = 10
"""Iterations averaged for an arm's task score (a current-policy estimate with the noise of cs_j reduced)."""
RULES = ("eval", "paper", "mean")


def final_score(cs: list[float]) -> float:
    """Task score at the end of a full training: the mean of the last EVAL_WINDOW finite cs_j."""
    tail = [v for v in cs[-EVAL_WINDOW:] if v is not None and math.isfinite(v)]
    return float(np.mean(tail)) if tail else math.nan


@dataclass
class Replay:
    """One replayed run: after each selection step, the env steps spent and each rule's task score."""

    env_steps: np.ndarray
    """(steps,) env steps spent after each step."""
    score: dict[str, np.ndarray]
    """rule -> (steps,) task score of the arm the rule picks after each step."""
    pulls: np.ndarray
    """(K,) selection steps each arm got."""
    picked: dict[str, int]
    """rule -> the arm picked at the end."""


class CurveSet:
    """Recorded curves: ``cs[k]`` (n_iters,) per candidate, numpy, NaN where unknown."""

    def __init__(self, record: dict):
        self.record = record
        self.names = list(record["curves"])
        self.n_iters = int(record["n_iters"])
        self.env_steps_per_iter = int(record["env_steps_per_iter"])
        cs = [[math.nan if v is None else v for v in record["curves"][n]["cs"]] for n in self.names]
        if any(len(c) < self.n_iters for c in cs):
            raise ValueError(f"curves of {record['task']} are incomplete ({min(map(len, cs))}/{self.n_iters} "
                             "iterations): resume the measurement first")
        self.cs = np.array([c[: self.n_iters] for c in cs], dtype=np.float64)

    def score_at(self, k: int, iters: int) -> float:
        """Task score of arm k's policy after ``iters`` iterations (held at the end of its curve)."""
        i = min(max(iters, 1), self.n_iters)
        tail = self.cs[k, max(0, i - EVAL_WINDOW) : i]
        tail = tail[np.isfinite(tail)]
        return float(tail.mean()) if tail.size else -math.inf

    def reference(self, name: str) -> float:
        return final_score(list(self.cs[self.names.index(name)]))


def replay(curves: CurveSet, selector: str, budget: float, seed: int, gamma: float = 0.9,
           iters_per_step: int | None = None, selector_args: dict | None = None,
           arms: list[str] | None = None) -> Replay:
    """One single-mode run of ``selector`` on ``curves`` (``arms``: the candidates it chooses among;
    default every candidate but the sparse baseline)."""
    names = arms or [n for n in curves.names if n != curves.record.get("sparse")]
    idx = [curves.names.index(n) for n in names]
    K, n_iters = len(idx), curves.n_iters
    N = iters_per_step or max(1, n_iters // 100)
    kwargs = dict(selector_args or {})
    order = np.random.default_rng(seed).permutation(K) if selector == "naive" else np.arange(K)
    if selector == "naive":
        kwargs.setdefault("steps_per_arm", math.ceil(n_iters / N))
    sel = make_selector(selector, K, seed=seed, **kwargs)
    done = np.zeros(K, dtype=np.int64)  # iterations trained, per arm (in replay order)
    best_step = np.full(K, -math.inf)
    total_steps = int(budget * n_iters) // N
    env_steps, scores = [], {r: [] for r in RULES}
    for _ in range(total_steps):
        j = sel.select()
        k = idx[order[j]]
        seg = curves.cs[k, np.minimum(np.arange(done[j], done[j] + N), n_iters - 1)]
        u = weighted_step_utility(list(seg), gamma)
        done[j] += N
        if math.isfinite(u):
            best_step[j] = max(best_step[j], u)
        sel.update(j, u)
        env_steps.append(int(done.sum()) * curves.env_steps_per_iter)
        trained = [m for m in range(K) if done[m] > 0]
        current = {m: curves.score_at(idx[order[m]], int(done[m])) for m in trained}
        by_rule = {
            "eval": max(trained, key=lambda m: current[m]),
            "paper": max(trained, key=lambda m: best_step[m]),
            "mean": sel.best_arm() if sel.best_arm() is not None else trained[0],
        }
        for r, m in by_rule.items():
            scores[r].append(current.get(m, -math.inf))
    picked = {r: names[order[by_rule[r]]] for r in RULES} if total_steps else {}
    pulls = np.zeros(K, dtype=np.int64)
    pulls[order] = done // N
    return Replay(np.array(env_steps), {r: np.array(v) for r, v in scores.items()}, pulls, picked)


def normalised(score: np.ndarray, curves: CurveSet) -> np.ndarray:
    """(score - sparse) / |human - sparse|, the paper's human-normalised score."""
    human, sparse = curves.reference(curves.record["human"]), curves.reference(curves.record["sparse"])
    return (score - sparse) / abs(human - sparse)


def steps_to_level(run: Replay, level: float, rule: str = "eval") -> float:
    """Env steps until the picked arm's task score first reaches ``level`` (inf if it never does)."""
    hit = np.flatnonzero(run.score[rule] >= level)
    return float(run.env_steps[hit[0]]) if hit.size else math.inf


def mean_ci(x: np.ndarray, z: float = 1.96) -> tuple[float, float]:
    """Mean and the half-width of its normal-approximation 95% confidence interval."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan
    return float(x.mean()), float(z * x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else 0.0


__all__ = ["EVAL_WINDOW", "RULES", "CurveSet", "Replay", "final_score", "mean_ci", "normalised", "replay",
           "steps_to_level"]
