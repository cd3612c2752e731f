"""Compiled rewards (``OrsoConfig.reward_compile``, issue 18): each candidate and the guard's checks of its
output traced into one graph (``sandbox.trace_reward``) and compiled by TorchInductor.

The compiled env must give the eager env's rewards (to float rounding) with the same physics, and run the
reward's Python only where it must: the first call, its trace, and one eager check at each new block size.
A graph frozen on one size is never used at another; a reward that cannot be traced runs eagerly. The
hostile programs are run compiled too (``tests/test_guard.py``); the CUDA test runs it all inside the
captured step graph.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from orso_warp import sandbox
from orso_warp.candidates import GuardedReward, candidate_from_code, load_candidate_file
from orso_warp.config import OrsoConfig, PPOConfig
from orso_warp.env import EnvConfig, OrsoEnv, RewardSlot
from orso_warp.orso import Orso
from orso_warp.task import get_task

LIMITS = sandbox.CallLimits(timeout_s=5.0, memory_mb=512, retained_mb=64)
N = 8
SIZE_BRANCH = '''import torch


def compute_reward(state):
    if state["actions"].shape[0] > 5:
        return torch.ones_like(state["pole_angle"]), {}
    return torch.zeros_like(state["pole_angle"]), {}
'''
SCALED = '''import torch


def compute_reward(state):
    return state["x"] * state["scale"], {}
'''
VALUE_BRANCH = '''import torch


def compute_reward(state):
    if bool((state["pole_angle"] > 0).any()):
        return state["pole_angle"] ** 2, {}
    return -state["pole_angle"], {}
'''


def run_pair(device: str, task: str, rewards: list[tuple[object, object]], layouts: list[tuple[int, list[int]]],
             steps: int, n: int = N) -> list[torch.Tensor]:
    """An eager env and a compiled one (same seed, same actions), ``rewards[i] = (eager fn, compiled fn)`` on
    block i of each layout (``layouts``: (first step, block sizes)); asserts the physics stay equal and
    returns the largest reward difference of each step."""
    envs = [OrsoEnv(get_task(task), EnvConfig(num_envs=n, device=device, seed=1)) for _ in range(2)]
    gen = torch.Generator(device=device).manual_seed(0)
    diffs = []
    for t in range(steps):
        for start, sizes in layouts:
            if t == start:
                cuts = [sum(sizes[:i]) for i in range(len(sizes) + 1)]
                for e, env in enumerate(envs):
                    env.set_reward_slots([RewardSlot(slice(a, b), pair[e], f"r{i}")
                                          for i, (a, b, pair) in enumerate(zip(cuts, cuts[1:], rewards))])
        actions = torch.rand(n, envs[0].num_actions, generator=gen, device=device) * 2 - 1
        with torch.inference_mode():
            (obs_a, rew_a, done_a, _), (obs_b, rew_b, done_b, _) = (env.step(actions) for env in envs)
            assert torch.equal(obs_a["policy"], obs_b["policy"]) and torch.equal(done_a, done_b), t
            diffs.append((rew_a - rew_b).abs().max())
    for env in envs:
        assert env.step_capture_errors() == {}
    return diffs


def guards(code_or_file, device: torch.device, k: int = 1) -> list[tuple[GuardedReward, GuardedReward]]:
    cand = load_candidate_file(code_or_file) if isinstance(code_or_file, Path) else candidate_from_code(code_or_file, "r")
    return [(GuardedReward(cand, device, LIMITS), GuardedReward(cand, device, LIMITS, compile=True)) for _ in range(k)]


def test_compiled_reward_gives_the_eager_numbers_without_its_python() -> None:
    # A recompilation after the check would come inside the step's capture on CUDA: here it raises, and the reward
    # would run eagerly with a note.
    # (config.patch, not monkeypatch: undoing a setattr on Dynamo's config module deletes the setting)
    pairs = guards(Path(get_task("cartpole").human_reward), torch.device("cpu"), k=2)
    with torch._dynamo.config.patch(error_on_recompile=True):
        diffs = run_pair("cpu", "cartpole", pairs, [(0, [4, 4]), (10, [3, 5]), (20, [4, 4])], steps=30)
    assert max(float(d) for d in diffs) <= 1e-5
    compiled = [c for _, c in pairs]
    assert [g.compile_note for g in compiled] == [None, None]
    # the first call (eager), its trace, one eager check at the new size; the other 27 calls ran the graph, and no
    # layout change (other sizes, other offsets in the env's buffers) recompiled it
    assert [g.python_calls for g in compiled] == [3, 3] and [e.python_calls for e, _ in pairs] == [30, 30]
    assert [g._graph_sizes for g in compiled] == [{4, 3}, {4, 5}]
    for eager, comp in pairs:
        assert comp.failure() is None
        a, b = eager.pop_component_means(), comp.pop_component_means()
        assert a.keys() == b.keys() and all(abs(a[k] - b[k]) <= 1e-5 * (1 + abs(a[k])) for k in a)


def test_a_graph_runs_only_at_sizes_where_it_gave_the_eager_numbers() -> None:
    """A branch on the batch size is frozen in the graph: at a size that takes the other branch the eager
    check sees the difference, and the reward stays eager (and right) from then on."""
    (eager, comp), (other_eager, other_comp) = pairs = guards(SIZE_BRANCH, torch.device("cpu"), k=2)
    diffs = run_pair("cpu", "cartpole", pairs, [(0, [6, 2]), (4, [4, 4]), (8, [6, 2])], steps=12)
    assert max(float(d) for d in diffs) == 0.0  # every call of the compiled env gave the eager numbers
    assert comp.compile_note is not None and "differs from the eager call at 4 worlds" in comp.compile_note
    assert comp._graph is None and comp.python_calls == 2 + 8  # from the other size on, every call eager
    # the second block takes the same branch at 2 and 4 worlds: its graph, checked at both, runs at both
    assert other_comp.compile_note is None and other_comp._graph_sizes == {2, 4} and other_comp.python_calls == 3


def test_a_reward_that_cannot_be_traced_runs_eagerly() -> None:
    pairs = guards(VALUE_BRANCH, torch.device("cpu"))
    diffs = run_pair("cpu", "cartpole", pairs, [(0, [N])], steps=5)
    assert max(float(d) for d in diffs) == 0.0
    comp = pairs[0][1]
    assert comp.compile_note and "data-dependent" in comp.compile_note and comp.python_calls == 1 + 5
    assert comp.failure() is None  # not the reward's fault: it is not quarantined


def test_a_changed_non_tensor_value_of_the_state_is_not_read_from_the_graph() -> None:
    """The graph holds the state's non-tensor values as constants: when one changes, the call is eager (and
    the stale graph is dropped), as a CUDA graph of the step would need a new capture."""
    guard = GuardedReward(candidate_from_code(SCALED, "scaled"), torch.device("cpu"), LIMITS, compile=True)
    x, ok = torch.arange(8.0), torch.zeros(8, dtype=torch.bool)
    with torch.inference_mode():
        assert torch.equal(guard({"actions": x[:, None], "x": x, "scale": 2.0}, ok)[0], 2 * x)
        assert guard._graph_sizes == {8} and guard.python_calls == 2
        assert torch.equal(guard({"actions": x[:, None], "x": x, "scale": 2.0}, ok)[0], 2 * x)
        assert guard.python_calls == 2  # from the graph
        assert torch.equal(guard({"actions": x[:, None], "x": x, "scale": 3.0}, ok)[0], 3 * x)
    assert guard._graph is None and "non-tensor values changed" in guard.compile_note


def test_trace_refuses_a_graph_that_writes() -> None:
    def writes(x: torch.Tensor, unstable: torch.Tensor):
        x.mul_(2.0)
        return x.sum(dim=1)

    x = torch.ones(4, 3)
    with pytest.raises(sandbox.NotTraceable, match="writes into a tensor"):
        sandbox.trace_reward(writes, [x, torch.zeros(4, dtype=torch.bool)], LIMITS, torch.device("cpu"))
    assert torch.equal(x, torch.ones(4, 3))  # traced on copies


def test_orso_split_run_with_compiled_rewards(tmp_path) -> None:
    shipped = Path(__file__).parents[1] / "rewards" / "cartpole"
    cands = tmp_path / "cands"
    cands.mkdir()
    for name in ("human.py", "upright_exp.py"):
        (cands / name).write_text((shipped / name).read_text())
    cfg = OrsoConfig(task="cartpole", candidates=str(cands), mode="split", num_blocks=2, num_envs=32, n_iters=6,
                     budget=1.0, iters_per_step=1, device="cpu", run_dir=str(tmp_path / "run"), progress=False,
                     record_episodes=0, eval_episodes=2, validation_envs=8, validation_steps=10, reward_compile=True,
                     ppo=PPOConfig(num_steps_per_env=8))  # fmt: skip
    run = Orso(cfg)
    summary = run.run()
    assert summary["env_steps"] == summary["budget_env_steps"]
    assert [g.compile_note for g in run.arms.guards] == [None, None]
    steps = summary["env_steps"] // cfg.num_envs  # env steps of every slot; each guard ran Python a few times only
    assert all(0 < g.python_calls < steps / 2 for g in run.arms.guards), [g.python_calls for g in run.arms.guards]


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("n,first,second", [(64, [16, 16, 16, 16], [8, 24, 16, 16]),
                                            (4096, [512] * 8, [1024, 256, 512, 512, 256, 512, 512, 512])])
def test_compiled_rewards_in_the_captured_step_graph_cuda(n: int, first: list[int], second: list[int]) -> None:
    """The human reward on K blocks, compiled, inside the captured step (a layout change included): the eager
    graphed env's rewards to float rounding, and no reward Python at the graph's replays. Cart-pole: its physics
    is deterministic on the GPU, so the two envs stay equal (the humanoid's contacts are not: the two envs
    were not bit-equal after one step on an H200, 2026-12-22)."""
    pairs = guards(Path(get_task("cartpole").human_reward), torch.device("cuda"), k=len(first))
    diffs = run_pair("cuda", "cartpole", pairs, [(0, first), (10, second)], steps=25, n=n)
    worst = float(torch.stack(diffs).max())
    print(f"compiled vs eager reward at {n} worlds, {len(first)} blocks, largest difference: {worst:.2e}")
    assert worst <= 1e-4
    compiled = [c for _, c in pairs]
    assert [g.compile_note for g in compiled] == [None] * len(first)
    # first call + trace; at the new layout an eager check where the size is new, then its capture runs the graph
    assert [g.python_calls for g in compiled] == [2 + (b != a) for a, b in zip(first, second)]
