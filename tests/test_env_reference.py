"""experiments/env_reference.py: the env alone replaying one of the whole loop's rollouts is that rollout."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
from env_reference import record_rollout, replay_difference, time_replay  # noqa: E402

from orso_warp.orso import Orso, OrsoConfig  # noqa: E402


@pytest.mark.parametrize("mode", ["single", "split"])
def test_replay_is_the_loops_rollout(tmp_path, mode):
    # cartpole's episodes end within a rollout here (random early policies fall), so the replay's resets
    # must draw the loop's noise too: the end states agree only if physics, actions and resets all do
    extra = {"baseline": "human"} if mode == "single" else {"mode": "split", "num_blocks": 3}
    run = Orso(OrsoConfig(task="cartpole", num_envs=24, device="cpu", n_iters=50, iters_per_step=1, budget=10.0,
                          progress=False, record_episodes=0, eval_episodes=0, run_dir=str(tmp_path / "run"), **extra))
    try:
        run.selection_step()
        rec = record_rollout(run)
        assert len(rec.actions) == run.cfg.ppo.num_steps_per_env
        assert not torch.equal(rec.state["sim/qpos"], rec.end_state["sim/qpos"])
        T = len(rec.actions)
        assert (rec.end_state["episode_length_buf"] < rec.state["episode_length_buf"] + T).any()  # a reset inside
        assert time_replay(run, rec, repeats=2) > 0
        assert replay_difference(run, rec) == 0.0
        # a replay of other actions is another trajectory: the comparison can fail
        rec.actions = [a.flip(0) for a in rec.actions]
        time_replay(run, rec, repeats=1)
        assert replay_difference(run, rec) > 0.0
    finally:
        run.close()
