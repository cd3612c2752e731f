"""What a step utility measures: hand-computed MetricWindow cases, and the collector's per-arm sums
checked against the env's own per-step outputs on a real MuJoCo Warp batch."""

from __future__ import annotations

import math

import pytest
import torch

from orso_warp.arms import PPOConfig, StockArmBank
from orso_warp.collector import ArmIteration, RolloutCollector
from orso_warp.utility import MetricWindow


def it(metric_sum=0.0, episodes=0.0, step_metric_sum=0.0, steps=0.0) -> ArmIteration:
    return ArmIteration(metric_sum, episodes, 0.0, step_metric_sum, steps, 0.0)


def test_mean_metric_is_the_average_over_every_step():
    w = MetricWindow("mean", min_episodes=32, max_age=10)
    assert w.cs(it(step_metric_sum=30.0, steps=60.0)) == pytest.approx(0.5)
    assert math.isnan(w.cs(it()))  # no stable step at all: unknown, not a stale value


def test_mean_metric_cannot_be_gamed_by_episode_length():
    """Two arms over one iteration of 100 world-steps each. The lunger scores 3 m/s for 10-step
    episodes and 0 while restarting (its worlds spend 90 steps getting up); the runner keeps 1 m/s over
    one long episode. Averaged per episode the lunger would win (3 > 1); per step it does not."""
    lunger, runner = MetricWindow("mean", 1, 10), MetricWindow("mean", 1, 10)
    u_lunger = lunger.cs(it(metric_sum=3.0 * 3, episodes=3, step_metric_sum=3.0 * 10, steps=100))
    u_runner = runner.cs(it(metric_sum=1.0, episodes=1, step_metric_sum=1.0 * 100, steps=100))
    assert u_lunger == pytest.approx(0.3) and u_runner == pytest.approx(1.0)


def test_sum_metric_window_takes_whole_recent_iterations():
    w = MetricWindow("sum", min_episodes=4, max_age=5)
    assert math.isnan(w.cs(it()))  # nothing finished yet: NaN, no partial fallback
    assert w.cs(it(metric_sum=30.0, episodes=3)) == pytest.approx(10.0)
    # 2 newer episodes are not enough: the window reaches back one whole iteration (5 episodes)
    assert w.cs(it(metric_sum=100.0, episodes=2)) == pytest.approx(130.0 / 5)
    assert w.cs(it(metric_sum=400.0, episodes=4)) == pytest.approx(100.0)  # 4 newest are enough


def test_sum_metric_window_is_bounded_in_age():
    w = MetricWindow("sum", min_episodes=10, max_age=3)
    w.cs(it(metric_sum=500.0, episodes=1))
    assert w.cs(it()) == pytest.approx(500.0)
    assert w.cs(it()) == pytest.approx(500.0)
    assert math.isnan(w.cs(it()))  # the only episode is now 3 iterations old: out of the window


def test_window_state_round_trip():
    a = MetricWindow("sum", 3, 4)
    for k in range(6):
        a.cs(it(metric_sum=float(k), episodes=1.0))
    b = MetricWindow("sum", 3, 4)
    b.load_state_dict(a.state_dict())
    assert b.cs(it(metric_sum=9.0, episodes=1)) == a.cs(it(metric_sum=9.0, episodes=1))


@pytest.mark.parametrize("task_name", ["cartpole", "ant"])
def test_collector_sums_match_the_env_outputs(env_factory, variant, task_name):
    """Two arms on slot blocks of one batch: each arm's sums are exactly the env's per-step outputs of
    its own slots (episode metrics and lengths of finished worlds; per-step metric for mean tasks)."""
    n, T = 8, 30
    task = variant("cartpole", episode_length=12) if task_name == "cartpole" else task_name  # episodes end in-window
    env = env_factory(task, num_envs=n, reward="human")
    bank = StockArmBank(2, env.get_observations(), env.num_actions, PPOConfig(num_steps_per_env=T, hidden_dims=(8,)),
                        env.device)
    slices = [slice(0, 3), slice(3, n)]
    bank.set_allocation(slices)
    slot_arm = torch.tensor([0, 0, 0, 1, 1, 1, 1, 1])
    seen = []
    step = env.step

    def recording_step(actions):
        out = step(actions)
        seen.append({k: v.clone() for k, v in out[3].items() if isinstance(v, torch.Tensor)})
        return out

    env.step = recording_step
    collector = RolloutCollector(env, 2, T)
    collector.rollout(bank, env.get_observations(), slot_arm)
    stats = collector.host_stats()
    for k, sl in enumerate(slices):
        metric = torch.stack([e["episode_metric"][sl] for e in seen])
        ended = ~torch.isnan(metric)
        lengths = torch.stack([e["episode_length"][sl] for e in seen]).float()
        assert stats[k].episodes == ended.sum().item()
        assert stats[k].metric_sum == pytest.approx(metric[ended].sum().item(), rel=1e-5, abs=1e-5)
        assert stats[k].length_sum == pytest.approx(lengths[ended].sum().item())
        if env.task.metric_reduction == "mean":
            per_step = torch.stack([e["task_metric"][sl] for e in seen])
            assert stats[k].steps == T * (sl.stop - sl.start)  # no world diverged here
            assert stats[k].step_metric_sum == pytest.approx(per_step.sum().item(), rel=1e-5, abs=1e-5)
        else:
            assert stats[k].steps == 0
    if task_name == "cartpole":
        assert all(s.episodes > 0 for s in stats)
