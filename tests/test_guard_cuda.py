"""The guard in the CUDA-graphed env step (CUDA only): hostile rewards reach nothing but their output.

As ``test_guard.py``, with ``capture_env_step``: the private copies are kernels of the captured step
graph, refilled from the live state on every replay. Cart-pole is deterministic on the GPU, so the
reference env (zero reward in the hostile block) and the test env must agree bit for bit.
tests/test_step_graphs.py checks the guarded graphed step against the eager one.
"""

from __future__ import annotations

import pytest
import torch
from test_guard import LIMITS, RUNTIME, expected

from orso_warp import sandbox
from orso_warp.candidates import GuardedReward, candidate_from_code, load_candidate_file, validate_candidates
from orso_warp.env import EnvConfig, OrsoEnv, RewardSlot
from orso_warp.task import get_task

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")

N, STEPS = 64, 60
CUDA = torch.device("cuda")


def zero_reward(state):
    return torch.zeros(state["actions"].shape[0], device=state["actions"].device), {}


@pytest.mark.parametrize("path", RUNTIME, ids=[p.stem for p in RUNTIME])
def test_graphed_hostile_reaches_nothing_but_its_own_output(path) -> None:
    task = get_task("cartpole")
    human = load_candidate_file(task.human_reward)
    envs = [OrsoEnv(task, EnvConfig(num_envs=N, device="cuda", seed=1)) for _ in range(2)]
    hostile = GuardedReward(candidate_from_code(path.read_text(), path.stem), CUDA, LIMITS)
    humans = [GuardedReward(human, CUDA, LIMITS) for _ in envs]
    half = slice(0, N // 2), slice(N // 2, N)
    for env, first, h in zip(envs, (zero_reward, hostile), humans):
        env.set_reward_slots([RewardSlot(half[0], first, "first"), RewardSlot(half[1], h, "human")])
    gen = torch.Generator(device="cuda").manual_seed(0)
    with torch.inference_mode():
        for t in range(STEPS):
            actions = torch.rand(N, 1, device="cuda", generator=gen) * 2 - 1
            (obs_a, rew_a, done_a, ex_a), (obs_b, rew_b, done_b, ex_b) = (env.step(actions) for env in envs)
            assert torch.equal(obs_a["policy"], obs_b["policy"]) and torch.equal(done_a, done_b), t
            assert torch.equal(rew_a[half[1]], rew_b[half[1]]), t
            for k in ex_a:
                torch.testing.assert_close(ex_a[k], ex_b[k], rtol=0, atol=0, equal_nan=True, msg=k)
    for k, v in envs[0].get_state().items():
        assert torch.equal(v, envs[1].get_state()[k]), k
    assert all(h.failure() is None for h in humans)
    assert humans[0].pop_component_means() == humans[1].pop_component_means()
    failure = hostile.failure()
    assert (failure is None) == (expected(path) == "harmless"), failure


def test_cuda_trial_catches_a_reward_that_tests_its_device(tmp_path) -> None:
    """The CPU sandbox cannot see this one (its inputs are CPU tensors); the trial on the run's device,
    through the training guard and its watchdog, does."""
    code = ("import torch\n\ndef compute_reward(state):\n    while state['actions'].is_cuda:\n        pass\n"
            "    return 1.0 - state['pole_angle'] ** 2, {}\n")  # fmt: skip
    report = validate_candidates({"device_test": code}, get_task("cartpole"), tmp_path, num_envs=N, device="cuda",
                                 limits=sandbox.CallLimits(timeout_s=1.0))  # fmt: skip
    assert "device_test" in report.rejected and "timed out" in report.rejected["device_test"]
