"""The ORSO loop end to end on CPU: real MuJoCo Warp cartpole, real rsl-rl PPO, small batches."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from orso_warp.arms import PPOConfig
from orso_warp.candidates import CandidateError
from orso_warp.mcap_read import read_mcap, validate_mcap
from orso_warp.orso import Orso, OrsoConfig
from orso_warp.run_dir import RunFolderError

FIXTURES = Path(__file__).parent / "fixtures"
FAILING = FIXTURES / "failing_rewards"
SHIPPED = Path(__file__).parents[1] / "rewards" / "cartpole"
DECOY = FIXTURES / "decoy_rewards" / "big_reward_decoy.py"


def candidate_set(folder: Path, files: dict[str, Path]) -> Path:
    """A candidate folder made of shipped/fixture files under new names."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, src in files.items():
        (folder / f"{name}.py").write_text(src.read_text())
    return folder


@pytest.fixture(scope="module")
def planted(tmp_path_factory) -> Path:
    """One good reward (the human-engineered one) among poor and adversarial shipped candidates, and a
    decoy whose own reward is by far the largest while its task metric is poor."""
    return candidate_set(tmp_path_factory.mktemp("planted"), {
        "good": SHIPPED / "human.py",
        "action_cost_only": SHIPPED / "action_cost_only.py",
        "fast_cart": SHIPPED / "fast_cart.py",
        "tilt_seeker": SHIPPED / "tilt_seeker.py",
        "decoy": DECOY,
    })


@pytest.fixture(scope="module")
def failing(tmp_path_factory) -> Path:
    """The shipped human reward plus rewards that fail at validation or only later, in training."""
    files = {p.stem: p for p in FAILING.glob("*.py")} | {"good": SHIPPED / "human.py"}
    return candidate_set(tmp_path_factory.mktemp("failing"), files)


def small_cfg(tmp_path: Path, name: str, **kw) -> OrsoConfig:
    base = dict(
        task="cartpole",
        candidates=None,
        num_envs=64,
        n_iters=40,
        budget=1.0,
        iters_per_step=1,
        device="cpu",
        run_dir=str(tmp_path / name),
        progress=False,
        record_episodes=0,
        eval_episodes=4,
        validation_envs=8,
        validation_steps=20,
        ppo=PPOConfig(num_steps_per_env=16),
    )
    return OrsoConfig(**(base | kw))


@pytest.mark.parametrize("mode,bank,seed", [("single", "stock", 0), ("single", "stock", 1), ("split", "stock", 0),
                                            ("split", "batched", 0)])
def test_planted_cartpole_d3rb_finds_the_good_reward(tmp_path, planted, mode, bank, seed):
    """One good reward among poor, adversarial and decoy ones: D3RB ends on it and spends most compute
    on it (the stacked bank too: the loop and the selector work unchanged on it), on two seeds."""
    cfg = small_cfg(tmp_path, mode, candidates=str(planted), mode=mode, num_blocks=5, bank=bank, seed=seed,
                    num_envs=80, selector_args={"scale": "absolute"})
    summary = Orso(cfg).run()
    assert summary["best_candidate"] == "good" and summary["best_rule"] == "eval"
    # Three answers to "which arm is best": the final evaluation (the default), the paper's rule (the
    # highest single-step utility) and the running mean; each names the arm and its score.
    best = summary["best"]
    assert set(best) == {"eval", "paper", "mean"} and best["eval"]["name"] == "good"
    assert summary["task_score"] == best["eval"]["score"] == max(best["eval"]["scores"].values())
    assert set(best["eval"]["scores"]) == {a["name"] for a in summary["arms"]}
    assert best["paper"]["score"] == best["paper"]["max"] and best["paper"]["max_task_metric"] is not None
    pulls = {a["name"]: a["pulls"] for a in summary["arms"]}
    total = sum(pulls.values())
    assert pulls["good"] == max(pulls.values())
    # Round robin alone would give each of the 5 arms 20%; the decoy's large reward buys it nothing.
    assert pulls["good"] / total >= (0.4 if mode == "single" else 0.5), pulls
    assert pulls["decoy"] < pulls["good"] / 2, pulls
    steps = {a["name"]: a["env_steps"] for a in summary["arms"]}
    assert steps["good"] == max(steps.values())
    assert summary["env_steps"] == summary["budget_env_steps"]

    rd = Path(cfg.run_dir)
    history = [json.loads(line) for line in (rd / "history.jsonl").read_text().splitlines()]
    assert len(history) == summary["selection_steps"]
    assert all(sum(r["slots"]) == cfg.num_envs for r in history)
    if mode == "single":
        assert all(sorted(r["slots"])[-1] == cfg.num_envs for r in history)
    else:
        assert any(sum(1 for s in r["slots"] if s) > 1 for r in history)
    assert "d" in history[-1]["selector"] and "phi" in history[-1]["selector"]
    # Run-folder outputs a user looks at.
    for f in ("config.json", "summary.json", "plot.png", "state.pt", "timeline.mcap"):
        assert (rd / f).is_file(), f
    written = json.loads((rd / "config.json").read_text())  # the CPU's choice of the device-decided settings
    assert (written["learner_precision"], written["learner_compile"], written["reward_compile"]) == ("fp32", False, False)
    assert len(list((rd / "arms").glob("*.pt"))) == 5
    assert "unstable" in history[-1] and all(a["unstable_worlds"] == 0 for a in summary["arms"])
    assert list((rd / "tb").glob("events.out.tfevents.*"))
    counts = validate_mcap(rd / "timeline.mcap")
    assert counts["/selection"] == len(history)


def test_quarantine_and_rejection(tmp_path, failing):
    """Rejected at validation with a reason, or quarantined mid-run; the run completes on the rest."""
    cfg = small_cfg(tmp_path, "q", candidates=str(failing), n_iters=12, selector="round_robin")
    run = Orso(cfg)
    validation = json.loads((run.rd.candidates / "validation.json").read_text())
    assert "no_such_state" in validation["rejected"]["raises_always"]
    assert "NaN" in validation["rejected"]["nan_always"]
    assert sorted(validation["valid"]) == ["good", "nan_in_training", "raises_in_training"]
    assert "large batches" in validation["rejected"]["breaks_on_large_batches"]  # validated at the run's size
    assert (run.rd.candidates / "rejected" / "raises_always.py").is_file()
    summary = run.run()
    arms = {a["name"]: a for a in summary["arms"]}
    assert "boom" in arms["raises_in_training"]["quarantined"]
    assert "NaN" in arms["nan_in_training"]["quarantined"]
    assert arms["good"]["quarantined"] is None
    assert summary["best_candidate"] == "good"
    # After quarantine the slots go to the remaining arm: it gets every later step.
    history = run.rd.read_history()
    assert all(r["slots"][run.candidates.index(next(c for c in run.candidates if c.name == "good"))] == 64
               for r in history[3:])
    assert summary["env_steps"] == summary["budget_env_steps"]


def test_every_arm_quarantined_reports_no_best(tmp_path):
    """Candidates that pass validation and all fail in training: the run says so and names no best."""
    files = {n: FAILING / f"{n}.py" for n in ("raises_in_training", "nan_in_training")}
    cfg = small_cfg(tmp_path, "allq", candidates=str(candidate_set(tmp_path / "allq_set", files)), n_iters=12,
                    record_episodes=1)
    summary = Orso(cfg).run()
    assert summary["best_candidate"] is None and summary["best_arm"] is None
    assert summary["no_best"] == "every arm was quarantined"
    assert all(a["quarantined"] for a in summary["arms"])
    assert not (Path(cfg.run_dir) / "episodes").exists() and not (Path(cfg.run_dir) / "best").exists()


def test_a_training_failure_is_one_line_with_the_traceback_in_run_log(tmp_path, variant, capsys):
    """An error inside the loop (here a task whose termination breaks after a few steps) is not bad
    input: the CLI names it, where its traceback is, and how to resume; run.log holds the traceback."""
    calls = {"n": 0}
    base = variant("cartpole").terminated

    def breaks_later(env):
        calls["n"] += 1
        if calls["n"] > 40:
            raise RuntimeError("task bug at step 41")
        return base(env)

    task = variant("cartpole", terminated=breaks_later)
    from orso_warp.cli import main

    run_dir = tmp_path / "fails"
    with pytest.raises(SystemExit) as e:
        main(["train", "--task", task.name, "--baseline", "human", "--num-envs", "16", "--n-iters", "10",
              "--ppo.num-steps-per-env", "8", "--iters-per-step", "1", "--device", "cpu", "--no-progress",
              "--record-episodes", "0", "--validation-envs", "4", "--validation-steps", "5", "--preset", "gpu",
              "--run-dir", str(run_dir)])
    assert e.value.code == 1
    err = capsys.readouterr().err
    assert "training failed in selection step" in err and "RuntimeError: task bug at step 41" in err
    assert str(run_dir / "run.log") in err and f"orso-warp train --resume {run_dir}" in err
    log = (run_dir / "run.log").read_text()
    assert "Traceback" in log and "task bug at step 41" in log
    with pytest.raises(RuntimeError, match="task bug"):  # --debug: the full traceback instead
        main(["--debug", "train", "--resume", str(run_dir)])


def test_all_invalid_candidates_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("raises_always", "nan_always"):
        (bad / f"{name}.py").write_text((FAILING / f"{name}.py").read_text())
    (bad / "imports_os.py").write_text("import os\n\ndef compute_reward(state):\n    return state['cart_pos'], {}\n")
    with pytest.raises(CandidateError) as e:
        Orso(small_cfg(tmp_path, "x", candidates=str(bad)))
    msg = str(e.value)
    assert "no valid reward candidate among 3" in msg
    for name in ("raises_always", "nan_always", "imports_os"):
        assert name in msg
    assert "os" in msg


def test_device_decided_settings():
    """learner_precision="auto", learner_compile and reward_compile None: the fast path where the run is on
    CUDA (bf16 hidden layers, compiled learner and rewards with the batched bank; TF32 for stock rsl-rl),
    fp32 and eager on the CPU; a setting given explicitly is kept on every device."""
    def decided(device: str, **kw) -> tuple:
        c = OrsoConfig(**kw).for_device(device)
        return c.learner_precision, c.learner_compile, c.reward_compile

    assert decided("cpu") == ("fp32", False, False)
    assert decided("cuda:0") == ("bf16", True, True)
    assert decided("cuda:1", bank="stock") == ("tf32", False, True)
    assert decided("cpu", bank="stock") == ("fp32", False, False)
    given = dict(learner_precision="tf32", learner_compile=False, reward_compile=False)
    assert decided("cuda:0", **given) == ("tf32", False, False)
    assert decided("cpu", learner_precision="bf16", learner_compile=True, reward_compile=True) == ("bf16", True, True)
    OrsoConfig(bank="stock").for_device("cuda:0").validate()  # the stock bank's decided settings are valid


def test_bad_config_values(tmp_path, planted):
    for kw, text in [
        ({"budget": -1.0}, "budget"),
        ({"num_envs": 0}, "num_envs"),
        ({"mode": "split", "num_blocks": 5}, "multiple of num_blocks"),
        ({"utility_gamma": 2.0}, "utility_gamma"),
        ({"bank": "stock", "learner_compile": True}, "learner_compile"),
        ({"bank": "stock", "fused_rollout": True}, "fused_rollout"),
        ({"bank": "stock", "learner_precision": "bf16"}, "bf16"),
        ({"learner_precision": "fp16"}, "learner_precision"),
    ]:
        with pytest.raises(ValueError, match=text):
            Orso(small_cfg(tmp_path, f"c{text}", candidates=str(planted), **kw))
    with pytest.raises(ValueError, match="unknown selector"):
        Orso(small_cfg(tmp_path, "sel", candidates=str(planted), selector="thompson"))
    with pytest.raises(CandidateError, match="not found"):
        Orso(small_cfg(tmp_path, "nf", candidates=str(tmp_path / "missing")))


def test_baselines_human_metric_and_naive(tmp_path, planted):
    human = Orso(small_cfg(tmp_path, "human", baseline="human", n_iters=4)).run()
    metric = Orso(small_cfg(tmp_path, "metric", baseline="metric", n_iters=4)).run()
    assert [a["name"] for a in human["arms"]] == ["human"]
    assert [a["name"] for a in metric["arms"]] == ["task_metric"]
    assert human["env_steps"] == metric["env_steps"] == 4 * 64 * 16
    naive = Orso(
        small_cfg(tmp_path, "naive", candidates=str(planted), selector="naive", n_iters=3, budget=2.0,
                  human_run=str(tmp_path / "human"), sparse_run=str(tmp_path / "metric"))
    ).run()
    # Eureka-style: each candidate in turn for a full training (3 iterations), budget 2 x 3 = 6.
    pulls = [a["pulls"] for a in naive["arms"]]
    assert sorted(pulls, reverse=True) == [3, 3, 0, 0, 0]
    assert "human_normalised_score" in naive
    expected = (naive["task_score"] - metric["task_score"]) / abs(human["task_score"] - metric["task_score"])
    assert naive["human_normalised_score"] == pytest.approx(expected)


def _history(rd: Path) -> list[dict]:
    return [json.loads(line) for line in (rd / "history.jsonl").read_text().splitlines() if line.strip()]


@pytest.mark.parametrize("bank", ["stock", "batched"])
def test_resume_after_kill_equals_uninterrupted(tmp_path, planted, bank):
    """A run SIGKILLed mid-way and resumed has the same selection history as one never interrupted."""
    common = ["--bank", bank, "--task", "cartpole", "--candidates", str(planted), "--num-envs", "32", "--n-iters", "10",
              "--budget", "1", "--iters-per-step", "1", "--device", "cpu", "--no-progress", "--record-episodes",
              "0", "--validation-envs", "8", "--validation-steps", "20", "--ppo.num-steps-per-env", "8",
              "--preset", "gpu"]
    full = tmp_path / "full"
    killed = tmp_path / "killed"
    cmd = [sys.executable, "-m", "orso_warp.cli", "train", *common]
    subprocess.run([*cmd, "--run-dir", str(full)], check=True, capture_output=True, timeout=600)
    proc = subprocess.Popen([*cmd, "--run-dir", str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    while time.time() < deadline:
        if (killed / "history.jsonl").is_file() and len(_history(killed)) >= 4:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = _history(killed)
    assert 4 <= len(before) < 10, "the kill must land mid-run"

    summary = Orso.resume(killed).run()
    a, b = _history(full), _history(killed)
    assert len(a) == len(b) == 10
    for ra, rb in zip(a, b):
        assert ra["allocation"] == rb["allocation"]
        np.testing.assert_allclose(
            [u if u is not None else np.nan for u in ra["utility"]],
            [u if u is not None else np.nan for u in rb["utility"]],
            rtol=1e-5,
        )
    # The rows written before the kill are unchanged by the resume.
    assert [r["allocation"] for r in before] == [r["allocation"] for r in b[: len(before)]]
    assert summary["env_steps"] == summary["budget_env_steps"]


def test_resume_refuses_missing_and_existing(tmp_path):
    with pytest.raises(FileNotFoundError, match="no run to resume in .*nothing \\(no such folder\\)"):
        Orso.resume(tmp_path / "nothing")
    assert not (tmp_path / "nothing").exists()  # a mistyped folder is not made
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunFolderError, match="no run to resume in .*empty \\(config.json missing\\)"):
        Orso.resume(tmp_path / "empty")
    cfg = small_cfg(tmp_path, "once", baseline="human", n_iters=1)
    Orso(cfg).run()
    with pytest.raises(FileExistsError):
        Orso(cfg)


@pytest.mark.parametrize("bank", ["stock", "batched"])
def test_best_arm_recorded_to_mcap_and_record_command(tmp_path, bank):
    cfg = small_cfg(tmp_path, "rec", baseline="human", n_iters=2, record_episodes=2, bank=bank)
    Orso(cfg).run()
    episodes = sorted((Path(cfg.run_dir) / "episodes").glob("*.mcap"))
    assert len(episodes) == 2
    for ep in episodes:
        counts = validate_mcap(ep)
        assert counts["/scene"] == 1 and counts["/tf"] == counts["/reward"] >= 1
        msgs = read_mcap(ep)
        times = [t for t, _ in msgs["/tf"]]
        assert times == sorted(times)
        assert "upright" in msgs["/reward"][0][1]
    from orso_warp.cli import main

    before = episodes[0].read_bytes()
    with pytest.raises(SystemExit):  # ep0 is there: record refuses to overwrite it
        main(["record", cfg.run_dir, "--arm", "0", "--episodes", "1", "--device", "cpu"])
    assert episodes[0].read_bytes() == before
    main(["record", cfg.run_dir, "--arm", "0", "--episodes", "1", "--device", "cpu", "--overwrite"])
    assert len(list((Path(cfg.run_dir) / "episodes").glob("*.mcap"))) == 2  # overwrote ep0
    with pytest.raises(SystemExit):
        main(["record", cfg.run_dir, "--arm", "7"])


def test_guard_keeps_rewards_on_device_without_sync(tmp_path):
    """GuardedReward zeroes non-finite rewards on the device and reports them once per iteration."""
    from orso_warp.candidates import GuardedReward, candidate_from_code

    code = "import torch\n\ndef compute_reward(state):\n    r = state['x'] / state['y']\n    return r, {'ratio': r}\n"
    g = GuardedReward(candidate_from_code(code, "ratio"), torch.device("cpu"))
    ok = {"x": torch.ones(4), "y": torch.ones(4), "actions": torch.zeros(4, 1)}
    r, _ = g(ok)
    assert g.failure() is None
    bad = {"x": torch.zeros(4), "y": torch.zeros(4), "actions": torch.zeros(4, 1)}
    r, _ = g(bad)
    assert torch.isfinite(r).all() and (r == 0).all()
    assert g.failure() == "returned NaN or Inf"
    means = g.pop_component_means()
    assert set(means) == {"reward", "ratio"}


def test_guard_quarantines_a_reward_that_writes_its_state_mid_training():
    """A write into the state that validation could not see (it happens only later) is caught from the
    tensors' version counters, without a sync, and the reward is switched off with the reason."""
    from orso_warp.candidates import GuardedReward, candidate_from_code

    code = ("import torch\n\ndef compute_reward(state):\n    q = state['qpos']\n"
            "    if state['step'] > 2:\n        q.mul_(0.0)\n    return q.sum(dim=1), {}\n")
    g = GuardedReward(candidate_from_code(code, "writer"), torch.device("cpu"))
    qpos = torch.ones(4, 3)
    for step in range(5):
        g({"qpos": qpos[:, :3], "step": step, "actions": torch.zeros(4, 1)})
    assert g.failure() is not None and "modified state['qpos'] in place" in g.failure()
    assert int(g.call_count) == 3  # steps 0-2 ran; from step 3 on the arm's reward is zero


def test_plot_shows_every_selection_step(tmp_path, monkeypatch):
    """The slot-allocation panel spans each step from the previous row's env steps to its own, the first included."""
    from types import SimpleNamespace

    import matplotlib.axes

    from orso_warp.plots import plot_run

    drawn = {}
    real = matplotlib.axes.Axes.stackplot

    def spy(self, x, *ys, **kw):
        drawn.update(x=list(x), y=np.asarray(ys[0]).tolist(), step=kw.get("step"))
        return real(self, x, *ys, **kw)

    monkeypatch.setattr(matplotlib.axes.Axes, "stackplot", spy)
    arms = [SimpleNamespace(name=n, curve=[(100, 1.0)], quarantined=False) for n in ("a", "b")]
    history = [{"env_steps": 100, "slots": [8, 0]}, {"env_steps": 200, "slots": [0, 8]}]
    plot_run(SimpleNamespace(plot=tmp_path / "plot.png"), arms, history)
    assert drawn["x"] == [0, 100, 200] and drawn["step"] == "post"
    assert drawn["y"] == [[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]]  # arm a holds step 0 (0..100), arm b step 1 (100..200)
    assert (tmp_path / "plot.png").is_file()


def test_cpu_presets_fill_defaults_only_and_say_what_they_are(capsys):
    from orso_warp.cli import CPU_PRESETS, Train, apply_preset, flags_given

    smoke = apply_preset(Train(task="cartpole", preset="cpu-smoke"))
    assert (smoke.num_envs, smoke.n_iters, smoke.budget, smoke.device) == (64, 20, 1.0, "cpu")
    assert "SMOKE TEST" in capsys.readouterr().err
    learn = apply_preset(Train(task="cartpole", preset="cpu-learn", budget=3.0))  # a flag you pass wins
    assert (learn.n_iters, learn.budget, learn.iters_per_step) == (CPU_PRESETS["cpu-learn"]["n_iters"], 3.0, 4)
    assert "separate good from bad candidates" in capsys.readouterr().err
    gpu = apply_preset(Train(task="cartpole", preset="gpu"))
    assert gpu.num_envs == 4096 and gpu.device is None
    # From the command line a flag given with its default value wins too (budget 5.0 is OrsoConfig's).
    argv = ["--task", "cartpole", "--preset", "cpu-learn", "--budget", "5", "--no-progress"]
    given = flags_given(argv)
    assert {"task", "preset", "budget", "progress"} <= given
    learn = apply_preset(Train(task="cartpole", preset="cpu-learn", budget=5.0, progress=False), given)
    assert learn.budget == 5.0 and learn.n_iters == CPU_PRESETS["cpu-learn"]["n_iters"]


def test_each_iterations_numbers_are_read_after_the_next_rollout_is_launched(tmp_path, monkeypatch):
    """The loop reads an iteration's numbers (losses, metric sums, reward components) after launching the next
    rollout, so the GPU runs it through the host's bookkeeping (host_copy.py): the order of the calls; and a
    reward that fails in an iteration still ends the step before another rollout."""
    run = Orso(small_cfg(tmp_path, "order", baseline="human", iters_per_step=3, eval_episodes=0))
    events: list[str] = []
    rollout, stats = run.collector.rollout, run.bank.update_stats

    def logged_rollout(*args):
        events.append("rollout")
        return rollout(*args)

    def logged_stats():
        events.append("read")
        return stats()

    monkeypatch.setattr(run.collector, "rollout", logged_rollout)
    monkeypatch.setattr(run.bank, "update_stats", logged_stats)
    row = run.selection_step()
    assert events == ["rollout", "rollout", "read", "rollout", "read", "read"]
    assert len(run.arms.stats[0].curve) == 3 and row["env_steps"] == 3 * run.iter_env_steps
    assert run.arms.stats[0].env_steps == row["env_steps"] and set(row["losses"]["0"]) >= {"value", "surrogate"}

    def failing_rollout(*args):
        out = logged_rollout(*args)
        run.arms.guards[0].error = "planted failure"
        return out

    events.clear()
    monkeypatch.setattr(run.collector, "rollout", failing_rollout)
    run.selection_step()
    assert events == ["rollout", "read"]  # quarantined after its first iteration: no second rollout
    assert run.arms.stats[0].quarantined == "planted failure"
    run.close()
