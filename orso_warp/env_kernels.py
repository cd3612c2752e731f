"""The batched env's own per-world bookkeeping as Warp kernels (``env.py`` launches them in its step).

One launch each instead of ~10 torch ops each, and every launch is a node of the step's CUDA graph:
actions checked, clamped and scaled into ``ctrl``; episode ends (termination, time-outs, unstable
worlds); the finished episodes' task metric and the reward of unstable worlds zeroed.
"""

from __future__ import annotations

import warp as wp

# Counters: index into OrsoEnv._counts.
UNSTABLE, NONFINITE_ACTIONS = 0, 1


@wp.kernel
def apply_actions_kernel(
    actions_in: wp.array2d(dtype=float),
    action_scale: wp.array(dtype=float),
    actions: wp.array2d(dtype=float),
    ctrl: wp.array2d(dtype=float),
    counts: wp.array(dtype=wp.int64),
):
    """Non-finite actions zeroed (the world counted once), clamped to [-1, 1], scaled into ctrl."""
    i = wp.tid()
    bad = bool(False)  # noqa: UP018  (Warp: a dynamic variable, as it is set inside the loop)
    for j in range(actions.shape[1]):
        a = actions_in[i, j]
        if not wp.isfinite(a):
            a = 0.0
            bad = True
        a = wp.clamp(a, -1.0, 1.0)
        actions[i, j] = a
        ctrl[i, j] = a * action_scale[j]
    if bad:
        wp.atomic_add(counts, NONFINITE_ACTIONS, wp.int64(1))


@wp.kernel
def episode_ends_kernel(
    task_terminated: wp.array(dtype=bool),
    unstable: wp.array(dtype=bool),
    max_length: wp.int64,
    episode_length: wp.array(dtype=wp.int64),
    counts: wp.array(dtype=wp.int64),
    terminated: wp.array(dtype=bool),
    time_outs: wp.array(dtype=bool),
    dones: wp.array(dtype=bool),
    last_terminated: wp.array(dtype=bool),
):
    """Termination vs time-out of this step; a diverged world does neither (it is reset and counted)."""
    i = wp.tid()
    u = unstable[i]
    term = task_terminated[i] and not u
    length = episode_length[i] + wp.int64(1)
    episode_length[i] = length
    out = length >= max_length and not term and not u
    terminated[i] = term
    last_terminated[i] = term
    time_outs[i] = out
    dones[i] = term or out or u
    if u:
        wp.atomic_add(counts, UNSTABLE, wp.int64(1))


@wp.kernel
def episode_metrics_kernel(
    metric_step: wp.array(dtype=float),
    unstable: wp.array(dtype=bool),
    dones: wp.array(dtype=bool),
    episode_length: wp.array(dtype=wp.int64),
    reduce_mean: bool,
    reward: wp.array(dtype=float),
    metric_sum: wp.array(dtype=float),
    episode_metric: wp.array(dtype=float),
    ended_length: wp.array(dtype=wp.int64),
):
    """Accumulate the task metric; report the episode metric and length of worlds that finished."""
    i = wp.tid()
    if unstable[i]:
        reward[i] = 0.0  # a diverged world's reward is meaningless
    total = metric_sum[i] + metric_step[i]
    metric_sum[i] = total
    metric = total
    if reduce_mean:
        metric = total / float(wp.max(episode_length[i], wp.int64(1)))
    ended = dones[i] and not unstable[i]  # a diverged world did not finish an episode: not reported
    episode_metric[i] = wp.where(ended, metric, wp.nan)
    ended_length[i] = wp.where(dones[i], episode_length[i], wp.int64(0))
