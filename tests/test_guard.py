"""The in-run guard: untrusted reward code touches nothing but its own output (issue 20).

Each hostile program of ``fixtures/hostile/runtime/`` passes the static check and misbehaves only
when called. It runs in one block of a cart-pole env beside the human reward; a reference env with
the same seed and actions has a plain zero reward in that block. Everything the run sees must be
identical (observations, dones, extras, the task metric, the physics, the human arm's rewards and
logged means), and the hostile arm is quarantined with a bounded one-line reason, or, where the
program can only scribble on its own copies, nothing happens at all.
"""

from __future__ import annotations

import math
import re
import signal
import time
from pathlib import Path

import pytest
import torch

from orso_warp import sandbox
from orso_warp.candidates import (
    GuardedReward,
    RewardCandidate,
    candidate_from_code,
    check_integrity,
    load_candidate_file,
    record_reward_states,
    validation_batch_sizes,
)
from orso_warp.env import RewardSlot, make_env
from orso_warp.task import get_task

RUNTIME = sorted((Path(__file__).parent / "fixtures" / "hostile" / "runtime").glob("*.py"))
LIMITS = sandbox.CallLimits(timeout_s=1.0, memory_mb=512, retained_mb=64)
N, STEPS, CPU = 8, 80, torch.device("cpu")
HOSTILE, HEALTHY = slice(0, 4), slice(4, 8)


def expected(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# guard: "), path
    return first.removeprefix("# guard: ")


def human_guard() -> GuardedReward:
    return GuardedReward(load_candidate_file(get_task("cartpole").human_reward), CPU, LIMITS)


def zero_reward(state):
    return torch.zeros(state["actions"].shape[0]), {}


def run_pair(hostile_fn, steps: int = STEPS):
    """(reference env, test env, their human guards): same seed and actions; block 0:4 is zero / hostile."""
    envs = [make_env("cartpole", num_envs=N, device="cpu", seed=1) for _ in range(2)]
    humans = [human_guard(), human_guard()]
    for env, first, human in zip(envs, (zero_reward, hostile_fn), humans):
        env.set_reward_slots([RewardSlot(HOSTILE, first, "first"), RewardSlot(HEALTHY, human, "human")])
    gen = torch.Generator().manual_seed(0)
    for t in range(steps):
        actions = torch.rand(N, 1, generator=gen) * 2 - 1
        with torch.inference_mode():  # as the training loop steps
            (obs_a, rew_a, done_a, ex_a), (obs_b, rew_b, done_b, ex_b) = (env.step(actions) for env in envs)
            assert torch.equal(obs_a["policy"], obs_b["policy"]) and torch.equal(done_a, done_b)
            assert torch.equal(rew_a[HEALTHY], rew_b[HEALTHY]), t
            for k in ex_a:
                torch.testing.assert_close(ex_a[k], ex_b[k], rtol=0, atol=0, equal_nan=True, msg=k)
    for k, v in envs[0].get_state().items():
        assert torch.equal(v, envs[1].get_state()[k]), k
    assert humans[0].failure() is None and humans[1].failure() is None
    assert humans[0].pop_component_means() == humans[1].pop_component_means()
    return envs, humans


@pytest.mark.parametrize("compiled", [False, True], ids=["eager", "compiled"])
@pytest.mark.parametrize("path", RUNTIME, ids=[p.stem for p in RUNTIME])
def test_runtime_hostile_reaches_nothing_but_its_own_output(path: Path, compiled: bool) -> None:
    """Eager, and compiled (``reward_compile``: traced after its first call; a program whose graph would
    write, or that cannot be traced, stays eager with the same checks; the others run from their graph)."""
    guard = GuardedReward(candidate_from_code(path.read_text(), path.stem), CPU, LIMITS, compile=compiled)
    start = time.perf_counter()
    run_pair(guard)
    assert time.perf_counter() - start < 20  # a hang costs one watchdog period, once
    failure = guard.failure()
    if expected(path) == "harmless":
        assert failure is None, failure
    else:
        assert failure is not None and re.search(expected(path), failure), failure
        assert len(failure) <= sandbox.MAX_REASON_CHARS and "\n" not in failure


def test_validation_agrees_with_the_guard(tmp_path: Path) -> None:
    """The sandbox calls a reward the way training does: it rejects what the guard quarantines and
    passes the harmless ones (the same inputs: recorded at the run's batch size)."""
    states = record_reward_states(get_task("cartpole"), num_envs=N, steps=50, device="cpu")
    torch.save(states, tmp_path / "states.pt")
    codes = {p.stem: p.read_text() for p in RUNTIME}
    results = sandbox.validate_rewards(codes, tmp_path / "states.pt", timeout_s=2.0, memory_mb=512, workdir=tmp_path)
    for path in RUNTIME:
        r = results[path.stem]
        assert r.ok == (expected(path) == "harmless"), (path.stem, r.reason)
        assert len(r.reason) <= sandbox.MAX_REASON_CHARS and "\n" not in r.reason


def test_reward_sees_the_same_kind_of_tensors_in_validation_and_training() -> None:
    """Nothing a reward can read (tensor kind, layout, modes) tells a validation call from a training one."""
    seen: list[dict] = []

    def probe(state):
        probe_grad = torch.ones(1, requires_grad=True) * 2
        seen.append({k: (v.is_inference(), v.requires_grad, v.is_contiguous(), v.storage_offset(), v.stride(),
                         v.dtype, v.device, tuple(v.shape), probe_grad.requires_grad) for k, v in state.items()})
        return torch.zeros(state["actions"].shape[0]), {}

    env = make_env("humanoid", num_envs=4, device="cpu")  # its state holds strided views of qpos/qvel
    env.set_reward_slots([RewardSlot(slice(0, 4), GuardedReward(RewardCandidate("probe", "", probe), CPU), "probe")])
    with torch.inference_mode():
        env.step(torch.zeros(4, env.num_actions))
    recorded = record_reward_states(env.task, num_envs=4, steps=1, device="cpu")[0]
    sandbox.call_reward(probe, recorded, LIMITS, CPU)  # what the sandbox process does per recorded step
    training, validation = seen
    assert training == validation
    assert not any(kind[0] or kind[1] or kind[-1] for kind in training.values())


def test_private_copies_are_fresh_and_do_not_alias_their_sources() -> None:
    base = torch.arange(12.0).reshape(4, 3)
    with torch.inference_mode():
        metric = torch.ones(4)
    state = {"a": base[:, 0], "b": base[:, 1:], "m": metric, "t": torch.tensor([True, False, True, False]),
             "dt": torch.tensor(0.5), "step": 3}  # fmt: skip
    for grouped in (True, False):
        with sandbox.call_mode():
            copy = sandbox.private_state(state, grouped=grouped)
        assert list(copy) == list(state) and copy["step"] == 3
        for k in ("a", "b", "m", "t", "dt"):
            assert torch.equal(copy[k], state[k]) and copy[k].is_contiguous() and not copy[k].is_inference()
            copy[k].zero_()
        assert torch.equal(base, torch.arange(12.0).reshape(4, 3)) and bool(metric.all())


def test_nan_world_is_not_the_rewards_fault() -> None:
    """Issue 21: one world's physics goes NaN. The guarded human reward (cartpole) is not blamed, every
    world's reward equals the unguarded reward's (the diverged world's is 0), and so does the physics."""
    human = load_candidate_file(get_task("cartpole").human_reward)
    guard = GuardedReward(human, CPU, LIMITS)
    envs = [make_env("cartpole", num_envs=N, device="cpu", seed=1) for _ in range(2)]
    for env, fn in zip(envs, (human.fn, guard)):
        env.set_reward_slots([RewardSlot(slice(0, N), fn, "human")])
    gen = torch.Generator().manual_seed(0)
    for t in range(12):
        actions = torch.rand(N, 1, generator=gen) * 2 - 1
        if t == 3:
            for env in envs:
                env.sim.qvel[2, 1] = math.nan
        with torch.inference_mode():
            (obs_a, rew_a, _, ex_a), (obs_b, rew_b, _, ex_b) = (env.step(actions) for env in envs)
            assert torch.equal(rew_a, rew_b) and torch.equal(obs_a["policy"], obs_b["policy"]), t
            assert bool(ex_a["unstable"][2]) == (t == 3) and torch.equal(ex_a["unstable"], ex_b["unstable"])
    assert int(envs[1].unstable_count) == 1
    assert guard.failure() is None


def test_nan_in_a_healthy_world_is_still_the_rewards_fault() -> None:
    guard = GuardedReward(candidate_from_code(
        "import torch\n\ndef compute_reward(state):\n    r = 1.0 - state['pole_angle'] ** 2\n"
        "    return torch.where(state['cart_pos'] > 1e9, r, r / 0.0 * 0.0), {}\n", "nan"), CPU)  # fmt: skip
    unstable = torch.tensor([True, False, False, False])
    state = {"pole_angle": torch.zeros(4), "cart_pos": torch.zeros(4), "actions": torch.zeros(4, 1)}
    reward, _ = guard(state, unstable)
    assert torch.equal(reward, torch.zeros(4)) and guard.failure() == "returned NaN or Inf"


@pytest.mark.parametrize("then_raise", [False, True])
def test_tensor_class_patch_is_blocked_undone_and_blamed(then_raise: bool) -> None:
    """Code that gets past the static check (here: a trusted function standing in for it) and patches
    ``torch.Tensor``: the guard sees it after the call (also one that raises), undoes it and quarantines
    the arm; the healthy arm beside it is unaffected (the patch would have made every .sum() a mean)."""

    def patcher(state):
        torch.Tensor.sum = torch.Tensor.mean
        if then_raise:
            raise ValueError("patched, then raised")
        return torch.zeros(state["actions"].shape[0]), {}

    guard = GuardedReward(RewardCandidate("patcher", "", patcher), CPU, LIMITS)
    run_pair(guard, steps=5)
    assert guard.failure().startswith("TamperError: changed torch.Tensor.sum") and "restored" in guard.failure()
    assert "sum" not in vars(torch.Tensor) and sandbox.integrity.check() == []


def test_module_patch_is_found_by_the_selection_step_check() -> None:
    guards = [human_guard(), GuardedReward(RewardCandidate("patcher", "", lambda s: patch_mean(s)), CPU)]
    original = torch.mean
    state = {"pole_angle": torch.zeros(4), "cart_pos": torch.zeros(4), "cart_vel": torch.zeros(4),
             "pole_angvel": torch.zeros(4), "terminated": torch.zeros(4, dtype=torch.bool), "actions": torch.zeros(4, 1)}
    assert check_integrity(guards) == []
    guards[1](state)
    assert torch.mean is not original
    assert check_integrity(guards) == [1]  # only the guard that ran Python since the last check
    assert torch.mean is original and guards[1].failure().startswith("TamperError: changed torch.mean")
    assert guards[0].failure() is None and check_integrity(guards) == []


def patch_mean(state):
    torch.mean = torch.sum
    return torch.zeros(state["actions"].shape[0]), {}


def test_watchdog_keeps_an_earlier_timer() -> None:
    """pytest-timeout (and anyone else) may hold SIGALRM: its timer survives a guarded call, and one that
    falls due during a call still fires."""
    fired = []
    old = signal.signal(signal.SIGALRM, lambda *a: fired.append(time.monotonic()))
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        with pytest.raises(sandbox.RewardTimeout):
            sandbox.call_reward(lambda s: spin(), {}, sandbox.CallLimits(timeout_s=0.6), CPU)
        assert len(fired) == 1  # the earlier timer fired inside the call; ours still stopped the loop
        signal.setitimer(signal.ITIMER_REAL, 5.0)
        sandbox.call_reward(lambda s: 1, {}, sandbox.CallLimits(timeout_s=0.2), CPU)
        remaining, _ = signal.setitimer(signal.ITIMER_REAL, 0)
        assert 4.0 < remaining <= 5.0
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def spin():
    while True:
        pass


def test_memory_kept_after_a_call_is_bounded() -> None:
    """Reward code cannot keep anything (static check); a function that does is refused by measurement."""
    kept = []

    def hoarder(state):
        kept.append(torch.empty(2**27))  # 512 MB of address space per call (never touched)
        return torch.zeros(4), {}

    guard = GuardedReward(RewardCandidate("hoarder", "", hoarder), CPU, LIMITS)
    guard({"actions": torch.zeros(4, 1)})
    assert guard.failure().startswith("RewardMemoryError: memory limit") and len(kept) == 1
    kept.clear()


def test_output_contract_every_call_and_names_fixed_at_validation() -> None:
    code = "import torch\n\ndef compute_reward(state):\n    r = state['x'] * 1.0\n    return r, {'a': r}\n"
    cand = candidate_from_code(code, "c", component_names=["a", "b"])
    guard = GuardedReward(cand, CPU)
    guard({"x": torch.ones(4), "actions": torch.zeros(4, 1)})
    assert "differ from ['a', 'b']" in guard.failure()
    ok = GuardedReward(candidate_from_code(code, "c", component_names=["a"]), CPU)
    for _ in range(3):
        reward, comps = ok({"x": torch.ones(4, dtype=torch.float64), "actions": torch.zeros(4, 1)})
        assert reward.dtype == torch.float32 and list(comps) == ["a"]
    assert ok.failure() is None and ok.pop_component_means() == {"reward": 1.0, "a": 1.0}
    ok({"x": torch.ones(3), "actions": torch.zeros(4, 1)})
    assert ok.failure() == "ValueError: reward has shape (3,), expected (4,)"


def test_static_rules_of_state_across_calls() -> None:
    ok = "import math\nimport torch\nSCALE = 2.0 * math.pi\nPAIR = (1, 'a')\nDT = torch.float32\n\n" \
         "def compute_reward(state, k=3, *, w=(1.0, 2.0)):\n    f = lambda x, y=1: x + y\n    return state, {}\n"
    sandbox.check_source(ok)
    sandbox.compile_reward(ok)
    for bad, reason in [
        ("X = {'a': 1}", "immutable constants"),
        ("X = [1]", "immutable constants"),
        ("X = torch.Tensor", "not 'torch.Tensor'"),
        ("X = math.sqrt", "not 'math.sqrt'"),
        ("def compute_reward(state, c={}):\n    return state", "default arguments"),
        ("def compute_reward(state):\n    f = lambda c=[]: c\n    return state", "default arguments"),
        ("def compute_reward(state):\n    state['x'].y = 1\n    return state", "assignment to attribute '.y'"),
        ("def compute_reward(state):\n    state['x'].y += 1\n    return state", "assignment to attribute '.y'"),
        ("def compute_reward(state):\n    for state.x in []:\n        pass\n    return state", "attribute '.x'"),
        ("def compute_reward(state):\n    nonlocal state\n    return state", "'nonlocal' is not allowed"),
    ]:
        code = f"import torch\nimport math\n{bad}\n" + ("" if "compute_reward" in bad else "def compute_reward(s):\n    return s\n")
        with pytest.raises(sandbox.UnsafeCodeError, match=re.escape(reason)):
            sandbox.check_source(code)


def test_reasons_are_one_bounded_line() -> None:
    assert sandbox.short_reason("a\nb\r\x1b[31mc") == "a b [31mc"
    long = sandbox.short_reason("y" * 10_000)
    assert len(long) <= sandbox.MAX_REASON_CHARS and long.endswith("[8032 more]")


def test_validation_batch_sizes_cover_the_runs_blocks() -> None:
    assert validation_batch_sizes(4096) == [4096]
    assert validation_batch_sizes(64, "split", 4) == [16, 32, 48, 64]
    states = record_reward_states(get_task("cartpole"), steps=5, device="cpu", batch_sizes=[2, 6])
    assert [s["cart_pos"].shape[0] for s in states] == [2, 6, 2, 6, 2] and states[0]["dt"].shape == ()


def test_record_survives_a_reward_that_raises(tmp_path: Path) -> None:
    from orso_warp.record import rollout_and_write

    code = "import torch\n\ndef compute_reward(state):\n    return state['no_such_state'], {}\n"
    cand = candidate_from_code(code, "broken")
    task = get_task("cartpole")
    paths = rollout_and_write(task, lambda obs: torch.zeros(2, 1), cand, 2, tmp_path, "arm0_broken", {"task": "c"},
                              device="cpu")  # fmt: skip
    assert len(paths) == 2 and all(p.is_file() for p in paths)


def test_gym_reward_file_is_validated_at_its_batch_size() -> None:
    """The failing-in-training fixture passes validation at 16 envs; at the env's own 32 it does not."""
    import gymnasium

    path = Path(__file__).parent / "fixtures" / "failing_rewards" / "breaks_on_large_batches.py"
    with pytest.raises(ValueError, match="rejected: raised RuntimeError: boom"):
        gymnasium.make("orso_warp/Cartpole-v0", num_envs=32, device="cpu", reward_file=str(path))


def test_validation_refuses_rng_draws_and_patches_that_pass_the_checker(monkeypatch: pytest.MonkeyPatch) -> None:
    """Behind the static rules: the sandbox's per-call checks (trusted functions stand in for code that
    got past the checker)."""
    state = {"x": torch.zeros(4), "actions": torch.zeros(4, 1)}
    programs = {
        "rng": lambda s: (s["x"] + torch.rand(4) * 0.0, {}),
        "patch": lambda s: (s["x"] * 1.0, {}) if patch_mean(s) else None,
    }
    monkeypatch.setattr(sandbox.isolation, "compile_reward", lambda code, name: programs[name])
    rng = sandbox.evaluate_reward("", "rng", [state])
    assert not rng.ok and rng.reason == "drew from the global random number generator at recorded step 0"
    original = torch.sum
    patched = sandbox.evaluate_reward("", "patch", [state])
    assert not patched.ok and patched.reason.startswith("changed torch.mean at recorded step 0")
    assert torch.mean is not torch.sum and torch.sum is original and sandbox.integrity.check() == []
