"""Shared helpers for the simulator/env/task tests.

Warp compiles MuJoCo Warp kernels once per process (and caches them in ~/.cache/warp), so envs are
cheap to build after the first one of a model: tests build fresh small envs (4-8 worlds, CPU) rather
than share mutable ones.
"""

from __future__ import annotations

import dataclasses
import itertools
import traceback

import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

import orso_warp  # noqa: F401  (quiet Warp logging, gymnasium ids)
from orso_warp.env import OrsoEnv, RewardSlot, make_env
from orso_warp.task import Task, get_task, register_task

_counter = itertools.count()


@pytest.fixture
def variant():
    """``variant("cartpole", episode_length=5)``: a registered copy of a task with some fields replaced."""

    def make(base: str, **changes) -> Task:
        task = get_task(base)
        name = f"{base}_test{next(_counter)}"
        return register_task(dataclasses.replace(task, name=name, **changes))

    return make


@pytest.fixture
def env_factory():
    """``env_factory("ant", num_envs=4, reward="human")``: a small CPU env, optionally with the human reward."""

    def make(task: str | Task, num_envs: int = 4, seed: int = 0, reward: str | None = None, **kwargs) -> OrsoEnv:
        env = make_env(task, num_envs=num_envs, device="cpu", seed=seed, **kwargs)
        if reward == "human":
            from orso_warp.candidates import load_candidate_file

            cand = load_candidate_file(env.task.human_reward)
            env.set_reward_slots([RewardSlot(slice(0, num_envs), cand.fn, cand.name)])
        return env

    return make


def zeros_action(env: OrsoEnv) -> torch.Tensor:
    return torch.zeros(env.num_envs, env.num_actions)


class HostRoundTrips(TorchDispatchMode):
    """Records the torch ops that, on a GPU, make the host wait for the device or copy data to it.

    ``aten.lift_fresh`` is ``torch.tensor(python_data)`` (then copied to the device: a blocking
    copy); ``_local_scalar_dense`` / ``is_nonzero`` / ``nonzero`` are ``.item()``, ``bool(t)``,
    ``if t.any():`` and boolean-mask indexing. On the CPU backend these ops are recorded just the
    same, so a CPU test catches a host sync that would stall the GPU's hot loop.
    """

    KINDS = ("aten.lift_fresh", "aten._local_scalar_dense", "aten.is_nonzero", "aten.nonzero")

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[str] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if str(func).startswith(self.KINDS):
            where = [f for f in traceback.extract_stack()[:-1] if "site-packages" not in f.filename]
            self.seen.append(f"{func} at {where[-1].filename}:{where[-1].lineno}" if where else str(func))
        return func(*args, **(kwargs or {}))


def nudge_one_ulp(params: torch.Tensor, seed: int = 0) -> None:
    """Move every element of a parameter tensor one float32 step up or down (at random), in place.

    A run started from the nudged weights differs from the original by rounding alone; how far the two
    drift apart over a few PPO updates (Adam turns near-zero gradients into lr-sized steps, so rounding
    grows) is the yardstick for runs that compute the same thing with sums in another order (Inductor's
    fused kernels, atomics inside CUDA graphs), where no fixed tolerance holds on every card.
    """
    g = torch.Generator().manual_seed(seed)
    up = (torch.rand(params.shape, generator=g) < 0.5).to(params.device)
    with torch.no_grad():
        params.copy_(torch.where(up, torch.nextafter(params, params + 1), torch.nextafter(params, params - 1)))


def assert_within_rounding_drift(ref: dict[str, list[float]], other: dict[str, list[float]],
                                 twin: dict[str, list[float]] | list[dict[str, list[float]]],
                                 factor: float = 10.0) -> dict[str, float]:
    """Each field of ``other`` (a name -> its numbers) is as close to ``ref`` as ``factor`` times the drift of
    ``twin`` (the reference run from one-ulp-nudged weights, ``nudge_one_ulp``; with several twins, nudged by
    different draws, the largest drift), plus 1e-6 of the field's scale for fields that rounding leaves alone.
    A wrong loss, gradient or slot layout moves results by their own size, far past rounding's drift.
    Several twins matter for the fields that jump rather than drift (a step's utility: which episodes ended,
    where one world's pole crossing its limit a step earlier moves the mean): one twin may happen to cross
    no such edge. Returns each field's share of its bound (at most 1)."""
    twins = twin if isinstance(twin, list) else [twin]
    ratios = {}
    for name in ref:
        r_t, o_t, *w_ts = (torch.as_tensor(x[name], dtype=torch.float64).flatten() for x in (ref, other, *twins))
        assert all(r_t.shape == t.shape for t in (o_t, *w_ts)), name
        missing = r_t.isnan()  # (NaN: nothing to report there, e.g. an arm without slots; the same in every run)
        assert all(torch.equal(missing, t.isnan()) for t in (o_t, *w_ts)), f"{name}: NaN in one run only"
        r_t, o_t, w_ts = r_t[~missing], o_t[~missing], [t[~missing] for t in w_ts]
        if r_t.numel() == 0:
            continue
        d_other, d_twin = (o_t - r_t).abs().max().item(), max((w_t - r_t).abs().max().item() for w_t in w_ts)
        bound = factor * d_twin + 1e-6 * (1.0 + r_t.abs().max().item())
        ratios[name] = d_other / bound
        assert d_other <= bound, (f"{name}: {d_other:.3g} from the reference, beyond {factor} x the drift of "
                                  f"a run from one-ulp-nudged weights ({d_twin:.3g})")
    worst = max(ratios, key=ratios.get)
    print(f"drift within {factor} x the one-ulp twin's: at most {ratios[worst]:.2f} of the bound ({worst}), "
          f"{len(ratios)} fields")
    return ratios
