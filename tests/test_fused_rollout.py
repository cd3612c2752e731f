"""``fused_rollout``: the batched bank's rollout work inside the env step's graphs trains as the unfused loop.

Two ORSO runs with the same seed, one with ``fused_rollout``, must learn the same: every iteration's
utility, losses and episode statistics, and every arm's final weights. On the CPU nothing is captured,
so the fused path is the same work in the same order and must match bit for bit; that checks its
plumbing (the observations handed from one step to the next, time-outs, the per-arm sums, slot layouts
that change between selection steps). On CUDA (cartpole has no contacts, so its physics is
deterministic) the fused graphs must match the unfused graphs to float noise (``index_add_`` sums with
atomics, which PPO's Adam steps grow over the updates: on an H100, 2026-12-21, a surrogate loss near zero
differed by 1e-4 of itself after three steps), so there the fused run is held to the drift of an unfused run
from one-ulp-nudged weights, and the fused graphs must really be captured.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from conftest import assert_within_rounding_drift, nudge_one_ulp

from orso_warp.arms import PPOConfig
from orso_warp.orso import Orso, OrsoConfig


def _run(tmp_path: Path, fused: bool, mode: str, device: str, nudged: int | None = None) -> Orso:
    """One cartpole run; ``nudged``: the seed of a one-ulp nudge of the initial weights (None: none)."""
    cfg = OrsoConfig(task="cartpole", candidates=None, mode=mode, num_envs=64, n_iters=4, budget=2.0,
                     iters_per_step=2, device=device, run_dir=str(tmp_path / f"{mode}_{fused}_{nudged}"), progress=False,
                     record_episodes=0, eval_episodes=0, validation_envs=8, validation_steps=10,
                     fused_rollout=fused, ppo=PPOConfig(num_steps_per_env=12))
    orso = Orso(cfg)
    if nudged is not None:
        nudge_one_ulp(orso.bank.models.flat, seed=nudged)
    orso.run()
    return orso


_LEARNED = ("env_steps", "allocation", "utility", "unstable", "losses", "components")


def _numbers(x) -> list:
    """The numbers of a history row's field, in order (nested dicts and lists flattened)."""
    if isinstance(x, dict):
        return [v for k in sorted(x) for v in _numbers(x[k])]
    if isinstance(x, list | tuple):
        return [v for e in x for v in _numbers(e)]
    return [x]


def _assert_same_learning(a: Orso, b: Orso) -> None:
    """Every selection step's allocation, utilities, losses and components, and the final weights, bit for bit."""
    assert len(a.history) == len(b.history) > 0
    for ra, rb in zip(a.history, b.history, strict=True):
        for key in _LEARNED:
            assert _numbers(ra[key]) == _numbers(rb[key]), f"step {ra['step']}: {key} differs"
    assert torch.equal(a.bank.models.flat.detach().cpu(), b.bank.models.flat.detach().cpu())


def _learned_fields(orso: Orso) -> dict[str, list[float]]:
    """A run's learned numbers by name (each step's fields but the allocation, then the final weights); an arm
    without slots in a step (None) reads NaN, which matches only where the other run has none as well."""
    fields = {f"step {r['step']} {key}": [math.nan if x is None else float(x) for x in _numbers(r[key])]
              for r in orso.history for key in _LEARNED if key != "allocation"}
    fields["final weights"] = orso.bank.models.flat.detach().cpu().flatten().tolist()
    return fields


def _assert_learns_within_rounding_drift(unfused: Orso, fused: Orso, twins: list[Orso]) -> None:
    """The CUDA comparison: the same allocations, every other learned number within the drift of the ``twins``
    (unfused runs from one-ulp-nudged weights, each nudged by its own draw)."""
    for b in (fused, *twins):
        assert [r["allocation"] for r in unfused.history] == [r["allocation"] for r in b.history]
    assert_within_rounding_drift(_learned_fields(unfused), _learned_fields(fused), [_learned_fields(t) for t in twins])


@pytest.mark.parametrize("mode", ["split", "single"])
def test_fused_rollout_learns_as_the_unfused_one_cpu(tmp_path, mode):
    unfused, fused = _run(tmp_path, False, mode, "cpu"), _run(tmp_path, True, mode, "cpu")
    assert fused.collector.fused and fused.env._policy_step_graphs  # the fused path really ran
    assert not unfused.env._policy_step_graphs
    _assert_same_learning(unfused, fused)
    twin = _run(tmp_path, False, mode, "cpu", nudged=0)
    assert _learned_fields(twin) != _learned_fields(unfused)  # the nudge reached the learning
    _assert_learns_within_rounding_drift(unfused, fused, [twin])  # the CUDA test's comparison, on runs that pass it


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("mode", ["split", "single"])
def test_fused_rollout_graphs_learn_as_the_unfused_graphs_cuda(tmp_path, mode):
    unfused, fused = _run(tmp_path, False, mode, "cuda"), _run(tmp_path, True, mode, "cuda")
    # three twins: on an H200 (2026-12-21, the aligned layout) one twin's step-2 utility matched the reference
    # exactly while the fused run's was 0.0135 off, an episode ending a step apart (conftest.py)
    twins = [_run(tmp_path, False, mode, "cuda", nudged=seed) for seed in range(3)]
    assert fused.env._policy_step_graphs and fused.env.step_capture_errors() == {}
    assert all(call.captured for call, _ in fused.env._policy_step_graphs.values())
    _assert_learns_within_rounding_drift(unfused, fused, twins)
