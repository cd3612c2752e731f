"""The env step captured as CUDA graphs (CUDA only): replays equal the eager step.

Two envs with the same seed, one capturing its step (``capture_env_step``), one eager, get the same
actions; episodes are short so auto-resets (which draw from the env's generator inside the graph)
happen often. Everything a caller sees must match: observations, rewards, dones, extras, the reward
state, the worlds' state and the guards' logged component means.

Cartpole (no contacts) is deterministic on the GPU, so it must match bit for bit over the whole run.
MuJoCo Warp's contact physics is not: it sums with atomics, so two eager ant envs with the same seed
differ by ~1e-7 after a few steps, and the ant is chaotic (1e-3 after 20 steps on an H200). For the
ant the graphed env is given the eager env's state before every step, and floats must agree to 1e-4.
"""

from __future__ import annotations

import pytest
import torch

from orso_warp.candidates import (
    GuardedReward,
    RewardCandidate,
    candidate_from_code,
    load_candidate_file,
    metric_candidate_code,
)
from orso_warp.env import EnvConfig, OrsoEnv, RewardSlot

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")

N = 64
SYNCING_REWARD = (
    "import torch\n\n\ndef compute_reward(state):\n"
    "    a = state['actions'][:, 0]\n"
    "    if (a.abs() > 2.0).any():  # a host sync: cannot be captured\n"
    "        a = a * 0.0\n"
    "    return -a * a, {'effort': a * a}\n"
)


def _pair(variant, task: str):
    short = variant(task, episode_length=9)
    envs = [OrsoEnv(short, EnvConfig(num_envs=N, device="cuda", seed=3, capture_env_step=c)) for c in (True, False)]
    assert envs[0]._capture_step and not envs[1]._capture_step
    return envs


def _guards(env: OrsoEnv, codes: dict[str, str]) -> list[GuardedReward]:
    return [GuardedReward(candidate_from_code(code, name), env.device) for name, code in codes.items()]


def _bind(env: OrsoEnv, guards: list[GuardedReward], blocks: list[slice]) -> None:
    env.set_reward_slots([RewardSlot(b, g, g.name) for b, g in zip(blocks, guards)])


def _same(a: torch.Tensor, b: torch.Tensor, what: str, tol: float = 0.0) -> None:
    """Equal (floats within ``tol``, absolute and relative; other dtypes exactly)."""
    tol = tol if a.is_floating_point() else 0.0
    torch.testing.assert_close(a, b, rtol=tol, atol=tol, equal_nan=True, msg=lambda m: f"{what}: {m}")


def _assert_same_step(a, b, tol: float) -> None:
    (obs_a, rew_a, done_a, ex_a), (obs_b, rew_b, done_b, ex_b) = a, b
    _same(obs_a["policy"], obs_b["policy"], "obs", tol)
    _same(rew_a, rew_b, "reward", tol)
    _same(done_a, done_b, "dones")
    assert ex_a.keys() == ex_b.keys()
    for k in ex_a:
        _same(ex_a[k], ex_b[k], k, tol)


def _run(envs, guards_per_env, steps: int, gen: torch.Generator, tol: float = 0.0) -> None:
    """``tol > 0``: physics is not deterministic, so each step starts from the eager env's state."""
    graphed, eager = envs
    for _ in range(steps):
        actions = torch.rand(N, graphed.num_actions, device="cuda", generator=gen) * 2 - 1
        if tol > 0:
            graphed.set_state(eager.get_state())
        out = [env.step(actions) for env in envs]
        _assert_same_step(*out, tol=tol)
        for k in graphed.reward_state:
            _same(graphed.reward_state[k], eager.reward_state[k], f"reward_state[{k!r}]", tol)
    for name, state in graphed.get_state().items():
        _same(state, eager.get_state()[name], name, tol)
    means = [[g.pop_component_means() for g in gs] for gs in guards_per_env]
    assert [m.keys() for m in means[0]] == [m.keys() for m in means[1]]
    for a, b in zip(means[0], means[1]):
        assert a == pytest.approx(b, rel=tol, abs=tol)


@pytest.mark.parametrize(("task", "tol"), [("cartpole", 0.0), ("ant", 1e-4)])
def test_graphed_step_equals_eager_across_resets_and_slot_layouts(variant, task, tol):
    envs = _pair(variant, task)
    human = load_candidate_file(envs[0].task.human_reward)
    codes = {"human": human.code, "metric": metric_candidate_code(envs[0].task)}
    guards = [_guards(env, codes) for env in envs]
    gen = torch.Generator(device="cuda").manual_seed(0)
    layouts = [[slice(0, 32), slice(32, 64)], [slice(0, 48), slice(48, 64)], [slice(0, 32), slice(32, 64)]]
    for blocks in layouts:  # the third layout replays the first one's graph from the cache
        for env, gs in zip(envs, guards):
            _bind(env, gs, blocks)
        _run(envs, guards, steps=20, gen=gen, tol=tol)
    graphs = envs[0]._after_physics_graphs
    assert len(graphs) == 2 and all(call.captured for call, _ in graphs.values())
    assert envs[0]._apply_actions_graphed.captured
    # Worlds that a slot change resets, then more steps: still identical.
    mask = torch.zeros(N, dtype=torch.bool, device="cuda")
    mask[40:56] = True
    _same(envs[0].reset_worlds(mask)["policy"], envs[1].reset_worlds(mask)["policy"], "obs after reset_worlds", tol)
    _run(envs, guards, steps=10, gen=gen, tol=tol)
    assert all(g.failure() is None for gs in guards for g in gs)


def test_a_reward_that_syncs_runs_eagerly_and_is_not_blamed(variant):
    """A host sync cannot be captured: that layout's step falls back to eager, with the same results,
    and the reward is not quarantined for it."""
    envs = _pair(variant, "cartpole")
    guards = [_guards(env, {"syncing": SYNCING_REWARD}) for env in envs]
    for env, gs in zip(envs, guards):
        _bind(env, gs, [slice(0, N)])
    gen = torch.Generator(device="cuda").manual_seed(1)
    _run(envs, guards, steps=12, gen=gen)
    ((call, _),) = envs[0]._after_physics_graphs.values()
    assert not call.captured and call.capture_error is not None
    assert guards[0][0].failure() is None


def test_a_reward_that_raises_at_capture_is_quarantined_as_in_eager(variant):
    """An exception that is the reward's own fault (not the capture's) is caught by its guard and the
    captured layout gives that arm reward 0, exactly as the eager step does."""
    envs = _pair(variant, "cartpole")

    # The sandbox forbids module-level state, so a reward that fails from its second call is built directly.
    class Flaky:
        def __init__(self):
            self.calls = 0

        def __call__(self, state):
            self.calls += 1
            if self.calls > 1:
                raise ValueError("boom")
            return state["cart_pos"] * 0.0, {}

    guards = [[GuardedReward(RewardCandidate("flaky", "", Flaky()), env.device)] for env in envs]
    for env, gs in zip(envs, guards):
        _bind(env, gs, [slice(0, N)])
    gen = torch.Generator(device="cuda").manual_seed(2)
    _run(envs, guards, steps=5, gen=gen)
    assert guards[0][0].failure() == guards[1][0].failure() == "ValueError: boom"
    ((call, _),) = envs[0]._after_physics_graphs.values()
    assert call.captured and call.capture_error is None
