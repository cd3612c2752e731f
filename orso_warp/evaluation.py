"""The final evaluation: every live arm's latest policy, rolled out deterministically on the task metric.

It is the default "best arm" rule (the others are the selector's: the paper's highest single-step
utility and the highest running mean); ``best_arms`` answers all three for a run. One batched rollout on a fresh env: arm k's policy acts on its
own block of ``episodes`` worlds, each world plays one episode to its end, and the arm's score is its
task metric over those episodes, aggregated like a step utility (``utility.py``): for a per-step
metric the mean over every control step of the episodes (so episode length cannot game it), for an
episode-total metric the mean over the episodes. Diverged worlds are left out. Under torchrun every
rank plays ``episodes`` episodes per arm on its own worlds and the sums are reduced over ranks.
"""

from __future__ import annotations

import math

import torch

from orso_warp import distributed
from orso_warp.arms import ArmBank
from orso_warp.env import EnvConfig, OrsoEnv
from orso_warp.task import Task


@torch.inference_mode()
def evaluate_arms(task: Task, bank: ArmBank, arms: list[int], episodes: int, device: torch.device | str,
                  seed: int) -> dict[int, float]:
    """{arm: task score of its latest policy over ``episodes`` deterministic episodes} (NaN: none finished)."""
    if not arms or episodes < 1:
        return {}
    n = len(arms) * episodes
    env = OrsoEnv(task, EnvConfig(num_envs=n, device=str(device), seed=seed, capture_env_step=False,
                                  warn_without_reward=False))  # the task metric only
    dev = env.device
    slot_block = torch.arange(n, device=dev) // episodes  # block j: arm arms[j]
    per_step = task.metric_reduction == "mean"
    total = torch.zeros(n, device=dev)
    """Per world: its episode's metric (episode totals) or the sum of its per-step metric (per-step metrics)."""
    steps = torch.zeros(n, device=dev)
    alive = torch.ones(n, dtype=torch.bool, device=dev)
    stable = torch.ones(n, dtype=torch.bool, device=dev)
    obs = env.reset_all()
    actions = torch.zeros(n, env.num_actions, device=dev)
    for t in range(task.episode_length):
        for j, k in enumerate(arms):
            sl = slice(j * episodes, (j + 1) * episodes)
            actions[sl] = bank.act_inference(obs[sl], k)
        obs, _, dones, extras = env.step(actions)
        stable &= ~(alive & extras["unstable"])
        if per_step:
            total += torch.where(alive, extras["task_metric"], 0.0)
            steps += alive.float()
        else:
            ended = alive & dones & ~torch.isnan(extras["episode_metric"])
            total = torch.where(ended, extras["episode_metric"], total)
        alive &= ~dones
        if t % 50 == 49 and not bool(alive.any()):  # one host check every 50 steps
            break
    keep = stable.float()
    num = torch.zeros(len(arms), device=dev).index_add_(0, slot_block, total * keep)
    den = torch.zeros(len(arms), device=dev).index_add_(0, slot_block, (steps if per_step else torch.ones_like(total))
                                                        * keep)
    num, den = distributed.all_reduce_sum_(num), distributed.all_reduce_sum_(den)
    return {k: (float(s / c) if c > 0 else math.nan) for k, s, c in zip(arms, num.tolist(), den.tolist())}


def best_arms(run) -> dict[str, dict | None]:
    """The current set's best arm by each rule, {rule: {"arm", "name", "score", ...} | None}: "eval"
    (every live arm's latest policy played deterministically, ``evaluation.py``; the default),
    "paper" (the highest single-step utility, and that arm's highest per-iteration task metric) and
    "mean" (the highest running mean of step utilities). None where no arm qualifies (every arm
    quarantined, or nothing finite yet)."""
    stats = run.arms.stats
    live = [k for k, a in enumerate(stats) if not a.quarantined]
    out: dict[str, dict | None] = {}
    for rule, d in run.selector.best_arms().items():
        if d is None or d["arm"] not in live:
            out[rule] = None
            continue
        k = d["arm"]
        score = d["max"] if rule == "paper" else d["mean"]
        curve = [v for _, v in stats[k].curve if math.isfinite(v)]
        out[rule] = d | {"name": stats[k].name, "score": score, "max_task_metric": max(curve, default=None)}
    scores = evaluate_arms(run.task, run.bank, live, run.cfg.eval_episodes, run.device,
                           distributed.rank_seed(run.cfg.seed + 7))
    finite = {k: v for k, v in scores.items() if math.isfinite(v)}
    if finite:
        k = max(finite, key=finite.get)
        out["eval"] = {"arm": k, "name": stats[k].name, "score": finite[k], "episodes": run.cfg.eval_episodes,
                       "scores": {stats[j].name: v for j, v in scores.items()}}
    else:
        out["eval"] = None
    return out


__all__ = ["best_arms", "evaluate_arms"]
