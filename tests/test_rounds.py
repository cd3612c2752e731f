"""Iterative improvement inside a run (rounds.py): triggers, new candidate sets, fresh learners, resume.

CPU, real cartpole, tiny batches: n_iters = 2 so an arm has a "full training" after two iterations.
"""

from __future__ import annotations

import copy
import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from chat_server import ChatServer, Reply

from orso_warp import rounds
from orso_warp.arm_set import pad
from orso_warp.arms import PPOConfig, StockArmBank
from orso_warp.batched_bank import BatchedArmBank
from orso_warp.env import make_env
from orso_warp.generate import write_candidate_set
from orso_warp.generate.llm import LLMConfig, component_stats, feedback_for
from orso_warp.generate.parametric import ParametricGenerator
from orso_warp.orso import Orso, OrsoConfig
from orso_warp.run_dir import RunDir
from orso_warp.task import get_task

SHIPPED = Path(__file__).parents[1] / "rewards" / "cartpole"


def round_cfg(tmp_path: Path, name: str, candidates: Path, **kw) -> OrsoConfig:
    base = dict(
        task="cartpole", candidates=str(candidates), num_envs=32, n_iters=2, budget=5.0, iters_per_step=1,
        device="cpu", run_dir=str(tmp_path / name), progress=False, record_episodes=0, validation_envs=8,
        validation_steps=20, ppo=PPOConfig(num_steps_per_env=8), generator="parametric", rounds=2, eval_episodes=2,
    )  # fmt: skip
    return OrsoConfig(**(base | kw))


def history(run_dir: str | Path) -> list[dict]:
    return RunDir(run_dir).read_history()


@pytest.fixture(scope="module")
def parametric_set(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("param")
    write_candidate_set(ParametricGenerator(get_task("cartpole"), seed=0).sample(4), folder)
    return folder


class Spy(Orso):
    """Captures every arm's checkpoint right before and right after the new set replaces the arms."""

    def install_set(self, cands):
        self.before = [copy.deepcopy(self.bank.arm_state_dict(k)) for k in range(self.K)]
        super().install_set(cands)
        self.after = [copy.deepcopy(self.bank.arm_state_dict(k)) for k in range(self.K)]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory, parametric_set):
    """One uninterrupted two-round parametric run (also the reference of the resume test)."""
    tmp = tmp_path_factory.mktemp("full")
    run = Spy(round_cfg(tmp, "run", parametric_set, record_episodes=1))
    summary = run.run()
    return run, summary


# ---------------------------------------------------------------------------------------------
# (1) parametric rounds end to end
# ---------------------------------------------------------------------------------------------


def test_parametric_rounds(full_run, parametric_set):
    run, summary = full_run
    rd = run.rd
    rows = history(rd.path)
    assert {r["round"] for r in rows} == {0, 1}
    switch = next(i for i, r in enumerate(rows) if r["round"] == 1)
    assert [r["round"] for r in rows] == [0] * switch + [1] * (len(rows) - switch)
    (event,) = summary["generation"]
    assert event["status"] == "ok" and event["trigger"] == "n_iters" and event["step"] == switch
    assert rows[switch]["generation"][0]["round"] == 1  # the first row of the new set carries the event
    # trigger (a): at the switch some round-0 arm had n_iters iterations (single mode: one per step)
    pulls0 = np.sum([r["allocation"] for r in rows[:switch]], axis=0)
    assert pulls0.max() >= run.cfg.n_iters and all(np.sum([r["allocation"] for r in rows[:switch - 1]], 0) < 2)

    # round 1's folder: K candidates, half from scratch, half resampled around round 0's best
    folder = rd.candidates / "round1"
    validation = json.loads((folder / "validation.json").read_text())
    assert len(validation["valid"]) == run.K == 4 and validation["num_arms"] == 4
    assert sorted(p.stem for p in folder.glob("*.py")) == sorted(validation["valid"])
    manifest = json.loads((folder / "candidates.json").read_text())
    roles = [manifest[n]["role"] for n in validation["valid"]]
    assert roles == ["scratch", "scratch", "around_best", "around_best"]
    best0 = event["best"]
    names0 = json.loads((rd.candidates / "validation.json").read_text())["valid"]
    # round 0's best: the final evaluation of its live arms, run before its arms were replaced
    prev = torch.load(rd.state, weights_only=False)["rounds"]["prev_best"]
    evaluated = prev["rules"]["eval"]
    est0 = max(evaluated["scores"].values())
    assert best0 == {"name": evaluated["name"], "round": 0, "estimate": pytest.approx(est0)}
    assert set(evaluated["scores"]) == set(names0) and prev["name"] == names0[prev["arm"]]
    parent = json.loads((parametric_set / "candidates.json").read_text())[best0["name"]]["params"]
    for name in validation["valid"][2:]:
        entry = manifest[name]
        assert entry["parent"] == {"name": best0["name"], "round": 0}
        shared = set(entry["params"]) & set(parent)
        assert shared  # a child keeps the parent's blocks (one group may be toggled)
        assert all(abs(math.log(entry["params"][p] / parent[p])) < 3.0 for p in shared)
    assert not set(validation["valid"]) & set(names0)  # names stay unique across rounds
    assert (rd.arms / "round1").is_dir() and len(list((rd.arms / "round1").glob("*.pt"))) == 4
    assert len(list(rd.arms.glob("*.pt"))) == 4  # round 0's checkpoints are kept where record.py finds them

    # learners really re-initialised: new weights, no optimizer state, fresh normaliser and lr
    for k in range(run.K):
        b, a = run.before[k], run.after[k]
        assert not torch.equal(b["actor_state_dict"]["mlp.0.weight"], a["actor_state_dict"]["mlp.0.weight"])
        assert b["optimizer_state_dict"]["state"] and not a["optimizer_state_dict"]["state"]
        assert int(b["actor_state_dict"]["obs_normalizer.count"]) > 0
        assert int(a["actor_state_dict"]["obs_normalizer.count"]) == 0
        assert a["learning_rate"] == run.cfg.ppo.learning_rate
    assert all(a.pulls > 0 for a in run.arms.stats)  # the fresh selector tried every new arm

    # the summary's best is the best over both rounds by the final evaluation of each round's arms
    if summary["best_round"] == 1:
        assert summary["best_estimate"] > est0 and summary["best_candidate"] in validation["valid"]
    else:
        assert (summary["best_arm"], summary["best_candidate"]) == (prev["arm"], prev["name"])
        assert summary["best_estimate"] == pytest.approx(est0)
    assert summary["best"]["eval"]["score"] == pytest.approx(summary["best_estimate"])
    assert (rd.path / summary["best_checkpoint"]).is_file()
    best_json = json.loads((rd.path / "best" / "best.json").read_text())
    assert best_json["name"] == summary["best_candidate"] and best_json["round"] == summary["best_round"]
    # the recording is of the overall best, whichever round it came from
    prefix = "arm" if summary["best_round"] == 0 else f"round{summary['best_round']}_arm"
    assert list((rd.episodes).glob(f"{prefix}{summary['best_arm']}_{summary['best_candidate']}_ep0.mcap"))
    # round 0's best was copied to best/ when its arms were replaced; it can be replayed from there
    from orso_warp.record import record_checkpoint

    assert prev["round"] == 0 and (rd.path / prev["checkpoint"]).is_file()
    (path,) = record_checkpoint(rd, prev, 1, device="cpu")
    assert path.is_file() and path.name.startswith(f"arm{prev['arm']}_")
    # the timeline has every step of both rounds
    from orso_warp.mcap_read import read_mcap

    timeline = read_mcap(rd.timeline)["/selection"]
    assert [m["round"] for _, m in timeline] == [r["round"] for r in rows]


@pytest.mark.parametrize("bank_cls", [StockArmBank, BatchedArmBank])
def test_reset_arm_is_a_new_learner(bank_cls):
    """reset_arm(k) == the learner a new bank builds (same torch seed); the other arms are untouched."""
    env = make_env("cartpole", num_envs=16, device="cpu")
    cfg = PPOConfig(num_steps_per_env=4, hidden_dims=(16, 16))
    kw = {"use_cuda_graphs": False} if bank_cls is BatchedArmBank else {}
    bank = bank_cls(2, env.get_observations(), env.num_actions, cfg, "cpu", **kw)
    bank.set_allocation([slice(0, 8), slice(8, 16)])
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(cfg.num_steps_per_env):
            obs, rew, dones, extras = env.step(bank.act(obs))
            bank.process_env_step(obs, rew, dones, extras)
        bank.compute_returns(obs)
    bank.update()
    trained1 = bank.arm_state_dict(1)
    torch.manual_seed(123)
    bank.reset_arm(0)
    torch.manual_seed(123)
    fresh = bank_cls(2, env.get_observations(), env.num_actions, cfg, "cpu", **kw).arm_state_dict(0)
    got = bank.arm_state_dict(0)
    for key in ("actor_state_dict", "critic_state_dict"):
        for name, t in fresh[key].items():
            assert torch.equal(got[key][name], t), (key, name)
    assert got["optimizer_state_dict"]["state"] == {} and got["learning_rate"] == cfg.learning_rate
    after1 = bank.arm_state_dict(1)
    assert all(torch.equal(after1["actor_state_dict"][n], t) for n, t in trained1["actor_state_dict"].items())
    assert after1["optimizer_state_dict"]["state"]
    # the reset arm trains again
    with torch.inference_mode():
        for _ in range(cfg.num_steps_per_env):
            obs, rew, dones, extras = env.step(bank.act(obs))
            bank.process_env_step(obs, rew, dones, extras)
        bank.compute_returns(obs)
    assert set(bank.update()) == {0, 1}


# ---------------------------------------------------------------------------------------------
# (2) the regret trigger on synthetic curves
# ---------------------------------------------------------------------------------------------


def test_regret_trigger_on_synthetic_curves():
    best = [1.0, 2.0, 3.0, 4.0, 5.0]  # ms = 5
    assert rounds.regret([0.0] * 4, best) == 10.0
    assert rounds.regret([0.0, math.nan, 0.0, 0.0, 0.0], best) == 10.0  # NaN iterations skipped
    assert rounds.regret([0.0] * 4, [1.0, math.nan, 2.0, 3.0, 4.0, 5.0]) == 10.0
    assert not rounds.regret_trigger([[0.0] * 4], best)  # R = 10 == 5 sqrt(4): not above
    assert rounds.regret_trigger([[0.0] * 5], best)  # R = 15 > 5 sqrt(5)
    assert rounds.regret_trigger([[0.0] * 5, [0.5] * 5], best)  # R = 12.5 > 11.2
    assert not rounds.regret_trigger([[0.0] * 5, list(best)], best)  # one arm tracks the best: R = 0
    assert not rounds.regret_trigger([[0.0] * 5, [0.0, 0.0, 5.5]], best)  # one beats ms
    assert not rounds.regret_trigger([[0.0] * 5, []], best)  # an untried arm: no evidence yet
    assert not rounds.regret_trigger([[0.0] * 5, [math.nan] * 3], best)  # nor one with only NaN
    assert not rounds.regret_trigger([], best) and not rounds.regret_trigger([[0.0] * 9], [])
    # past its end the best curve is held at its last value
    assert rounds.regret([0.0] * 4, [1.0, 2.0]) == 7.0
    assert rounds.regret_trigger([[0.0] * 4], [1.0, 2.0])  # 7 > 2 sqrt(4)
    # negative metrics: the threshold uses |ms|
    assert rounds.regret_trigger([[-10.0, -10.0]], [-3.0, -2.0])  # R = 15 > 2 sqrt(2)
    assert not rounds.regret_trigger([[-3.0, -2.5]], [-3.0, -2.0])  # R = 0.5 < 2 sqrt(2)


def test_regret_trigger_is_per_iteration():
    # 12 PPO iterations = 3 selection steps of N = 4. Per iteration (the paper): R = 12 * 2 = 24 >
    # 4 sqrt(12) = 13.9. The same curves as per-step wacs, [2, 2, 2] against [4, 4, 4]: R = 6 <
    # 4 sqrt(3) = 6.9, so a per-step test (sqrt(N) stricter) would still wait.
    assert rounds.regret_trigger([[2.0] * 12], [4.0] * 12)
    assert not rounds.regret_trigger([[2.0] * 3], [4.0] * 3)


def test_round_trigger_plain_arguments():
    best = [1.0, 2.0, 3.0, 4.0, 5.0]
    z5 = [0.0] * 5

    def trig(curves, iterations, quarantined=None, best_curve=None, every_arm=False):
        q = quarantined or [False] * len(curves)
        return rounds.round_trigger(curves, iterations, q, n_iters=2, best_curve=best_curve, every_arm=every_arm)

    assert trig([[], []], [1, 2]) == "n_iters"
    assert trig([z5, z5], [1, 1]) is None  # round 0: no regret test
    assert trig([z5, z5], [1, 1], best_curve=best) == "regret"
    # a quarantined arm is not live: it neither blocks nor counts (but its iterations do for n_iters)
    assert trig([z5, [9.0]], [1, 1], [False, True], best) == "regret"
    assert trig([z5, [9.0]], [1, 3], [False, True], best) == "n_iters"
    assert trig([z5, [5.5]], [1, 1], best_curve=best) is None
    assert trig([[], []], [0, 0], [True, True], best) == "all_quarantined"
    # the naive (Eureka-style) selector: the set is done when every live arm had its full training
    assert trig([[], []], [2, 1], every_arm=True) is None
    assert trig([[], [], []], [2, 3, 0], [False, False, True], every_arm=True) == "n_iters"
    with pytest.raises(ValueError, match="one entry per arm"):
        rounds.round_trigger([z5], [1, 1], [False], n_iters=2)


def test_component_stats_and_feedback():
    rows = [
        {"round": 0, "components": {"1": {"upright": 1.0, "reward": 2.0, "episode_length": 10.0}}},
        {"round": 0, "components": {"0": {"upright": 9.0}, "1": {"upright": 0.5, "reward": 1.0}}},
        {"round": 1, "components": {"1": {"upright": 7.0}}},
        {"round": 0, "components": {"1": {"upright": 0.0, "reward": 0.0, "episode_length": 20.0}}},
    ]
    stats, lengths = component_stats(rows, 0, 1)
    assert stats == {"upright": (1.0, 0.5, 0.0), "reward": (2.0, 1.0, 0.0)} and lengths == [10.0, 20.0]
    text = feedback_for({"round": 0, "arm": 1, "curve": [float(i) for i in range(30)]}, rows)
    assert text.startswith("task metric: [0, 3, 6,") and "upright: max 1, mean 0.5, min 0" in text
    assert "episode length: [10, 20]" in text


# ---------------------------------------------------------------------------------------------
# (3) LLM rounds against the loopback chat server
# ---------------------------------------------------------------------------------------------

SCRATCH = """```python
import torch


def compute_reward(state):
    upright = 1.0 - state["pole_angle"] ** 2
    return upright, {"upright": upright}
```"""
IMPROVED = """Here is the improved reward.
```python
import torch


def compute_reward(state):
    upright_temperature = 0.25
    upright = torch.exp(-state["pole_angle"] ** 2 / upright_temperature)
    cart = -0.05 * state["cart_pos"] ** 2
    return upright + cart, {"upright": upright, "cart": cart}
```"""


@pytest.fixture(scope="module")
def shipped_pair(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("pair")
    for name in ("human", "upright_exp"):
        (folder / f"{name}.py").write_text((SHIPPED / f"{name}.py").read_text())
    return folder


def llm_cfg(tmp_path, name, candidates, server, **kw):
    return round_cfg(tmp_path, name, candidates, generator="llm", budget=3.0,
                     llm=LLMConfig(base_url=server.url, model="test-model", samples_per_call=1, max_attempts=2,
                                   max_retries=1, backoff_s=0.01, timeout_s=10.0), **kw)


def test_llm_round_from_the_server(tmp_path, shipped_pair):
    with ChatServer([Reply([SCRATCH]), Reply([IMPROVED])]) as server:
        run = Orso(llm_cfg(tmp_path, "llm", shipped_pair, server))
        summary = run.run()
    rows = history(run.rd.path)
    assert {r["round"] for r in rows} == {0, 1} and summary["generation"][0]["status"] == "ok"
    folder = run.rd.candidates / "round1"
    valid = json.loads((folder / "validation.json").read_text())["valid"]
    assert valid == ["cartpole_llm000", "cartpole_llm001"]
    assert (folder / "cartpole_llm001.py").read_text().strip() == IMPROVED.split("```python\n")[1].split("```")[0].strip()
    manifest = json.loads((folder / "candidates.json").read_text())
    assert [manifest[n]["origin"] for n in valid] == ["llm", "llm"]
    assert [manifest[n]["role"] for n in valid] == ["scratch", "around_best"]
    assert [c.name for c in run.candidates] == valid
    # the first request is from scratch; the second is the improvement prompt on the best so far
    assert len(server.requests) == 2
    assert len(server.requests[0].body["messages"]) == 2
    improve = server.requests[1].body["messages"]
    assert [m["role"] for m in improve] == ["system", "user", "user"]
    best = run.rounds.prev_best
    assert best["round"] == 0 and best["name"] in ("human", "upright_exp")
    assert best["code"].strip() in improve[2]["content"]
    feedback = feedback_for(best, [r for r in rows if r["round"] == 0])
    assert feedback in improve[2]["content"]
    assert "task metric: [" in feedback and "episode length" in feedback and "upright: max" in feedback
    assert (run.rd.path / "llm_log" / "log.jsonl").is_file()
    assert summary["env_steps"] == summary["budget_env_steps"]


def test_llm_outage_keeps_the_current_set(tmp_path, shipped_pair, caplog):
    caplog.set_level(logging.ERROR, logger="orso_warp.rounds")
    with ChatServer([Reply(status=500) for _ in range(20)]) as server:
        cfg = llm_cfg(tmp_path, "down", shipped_pair, server)
        run = Orso(cfg)
        summary = run.run()
    rows = history(run.rd.path)
    steps = int(cfg.budget * cfg.n_iters)
    assert len(rows) == steps and [r["step"] for r in rows] == list(range(steps))
    assert all(r["round"] == 0 for r in rows)
    (event,) = summary["generation"]
    assert event["status"] == "failed" and "HTTP 500" in event["error"] and event["round"] == 1
    assert any("candidate generation failed" in rec.getMessage() for rec in caplog.records)
    assert [r.get("generation") for r in rows if r.get("generation")] == [[event]]
    assert not (run.rd.candidates / "round1").exists()
    assert summary["round"] == 0 and summary["best_round"] == 0
    assert summary["env_steps"] == summary["budget_env_steps"]
    assert len(server.requests) == 2  # one request and its one retry; no second attempt (rounds = 2)

    # A new set with fewer valid candidates than arms: the extra arm holds a placeholder and is retired.
    run.rounds.round = 1
    run.install_set(pad(run.candidates[:1], run.K))
    assert run.candidates[1].name == "unused1" and "no valid candidate" in run.arms.stats[1].quarantined
    for _ in range(2):
        assert run.selection_step()["allocation"] == [1, 0]
    run.save()
    assert [p.name for p in (run.rd.arms / "round1").glob("*.pt")] == [f"0_{run.candidates[0].name}.pt"]


# ---------------------------------------------------------------------------------------------
# (4) resume across a round boundary
# ---------------------------------------------------------------------------------------------


class Killed(Exception):
    pass


class Interrupted(Orso):
    """Dies like a killed process: during the next generation, or right after a given checkpoint."""

    die_in_generation = False
    die_after_step: int | None = None

    def _new_round(self, reason):
        if Interrupted.die_in_generation:
            raise KeyboardInterrupt("killed while generating")  # not an Exception: not a 'failed generation'
        return super()._new_round(reason)

    def save(self):
        super().save()
        if Interrupted.die_after_step is not None and self.step_index == Interrupted.die_after_step:
            raise Killed(f"killed after step {self.step_index}")


def test_resume_across_a_round_boundary(tmp_path, full_run, parametric_set):
    ref_run, ref_summary = full_run
    ref = history(ref_run.rd.path)
    switch = next(i for i, r in enumerate(ref) if r["round"] == 1)
    cfg = round_cfg(tmp_path, "killed", parametric_set)

    Interrupted.die_in_generation, Interrupted.die_after_step = True, None
    with pytest.raises(KeyboardInterrupt):
        Interrupted(cfg).run()  # killed mid-generation: round 1 never started
    assert {r["round"] for r in history(cfg.run_dir)} == {0} and len(history(cfg.run_dir)) == switch

    Interrupted.die_in_generation, Interrupted.die_after_step = False, switch + 2
    with pytest.raises(Killed):
        Interrupted.resume(cfg.run_dir).run()  # round 1 started, then killed two steps in
    before = history(cfg.run_dir)
    assert len(before) == switch + 2 and [r["round"] for r in before][switch - 1:] == [0, 1, 1]
    assert torch.load(RunDir(cfg.run_dir).state, weights_only=False)["rounds"]["round"] == 1

    Interrupted.die_after_step = None
    run = Orso.resume(cfg.run_dir)
    assert run.round == 1 and [c.name for c in run.candidates] == [c.name for c in ref_run.candidates]
    summary = run.run()
    got = history(cfg.run_dir)
    assert len(got) == len(ref)
    for a, b in zip(ref, got):
        assert (a["round"], a["allocation"]) == (b["round"], b["allocation"])
        np.testing.assert_allclose([np.nan if u is None else u for u in a["utility"]],
                                   [np.nan if u is None else u for u in b["utility"]], rtol=1e-5)
        assert ("generation" in a) == ("generation" in b)
    assert [r["allocation"] for r in before] == [r["allocation"] for r in got[: len(before)]]
    for key in ("best_round", "best_arm", "best_candidate", "round", "env_steps"):
        assert summary[key] == ref_summary[key], key
    assert [e["candidates"] for e in summary["generation"]] == [e["candidates"] for e in ref_summary["generation"]]
