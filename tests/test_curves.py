"""Learning curves measured once (real MuJoCo Warp cartpole, real PPO, on CPU) and selectors replayed on
recorded curves with the loop's rules (hand-made curves with known answers)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from orso_warp.config import PPOConfig
from orso_warp.curves import CurvesConfig, measure_curves
from orso_warp.replay import CurveSet, mean_ci, normalised, replay, steps_to_level

SHIPPED = Path(__file__).parents[1] / "rewards" / "cartpole"


def test_curves_of_a_set_are_measured_resumably(tmp_path):
    """Every candidate (plus the human and sparse references) trains on its own block of worlds for
    n_iters; a stop at the time limit leaves an incomplete record that the same command, run again, completes
    (a run folder holding another measurement, or this one with other settings, is refused)."""
    folder = tmp_path / "set"
    folder.mkdir()
    (folder / "fast_cart.py").write_text((SHIPPED / "fast_cart.py").read_text())
    cfg = CurvesConfig(task="cartpole", candidates=str(folder), num_envs=16, n_iters=5, seed=3, device="cpu",
                       run_dir=str(tmp_path / "run"), out=str(tmp_path / "curves.json"), progress=False,
                       ppo=PPOConfig(num_steps_per_env=8, hidden_dims=(16,)), stop_after_s=1e-3)
    first = measure_curves(cfg)
    assert not first["complete"] and first["iterations_done"] < 5
    assert json.loads((tmp_path / "curves.json").read_text()) == first  # the partial record is kept
    with pytest.raises(FileExistsError, match="already holds a run"):  # not this file's measurement
        measure_curves(dataclasses.replace(cfg, out=str(tmp_path / "other.json")))
    with pytest.raises(ValueError, match=r"other settings \(n_iters\)"):  # a resume would ignore the new n_iters
        measure_curves(dataclasses.replace(cfg, n_iters=6))
    record = measure_curves(dataclasses.replace(cfg, stop_after_s=None))  # the same command, no time limit
    assert record["complete"] and record["iterations_done"] == 5
    assert set(record["curves"]) == {"fast_cart", "human", "task_metric"}
    assert record["human"] == "human" and record["sparse"] == "task_metric"
    assert record["num_envs"] == 16 and record["env_steps_per_iter"] == 16 * 8
    assert record["learner_precision"] == "tf32"  # curves keep their committed files' TF32 (a no-op on CPU), recorded
    for name, c in record["curves"].items():
        assert len(c["cs"]) == 5 and c["quarantined"] is None, name
        assert all(v is None or v >= 0 for v in c["cs"])  # steps upright per episode
    assert record["provenance"]["versions"]["rsl-rl-lib"]
    history = [json.loads(line) for line in (tmp_path / "run" / "history.jsonl").read_text().splitlines()]
    assert all(r["slots"] == [16, 16, 16] for r in history)  # every arm on its own block, every iteration
    assert CurveSet(record).cs.shape == (3, 5)


def test_a_set_is_measured_a_group_per_run_and_each_run_continues_from_the_file(tmp_path):
    """group_size: each run trains the next candidates the result file lacks (the references first) and adds
    their curves; running a stopped group's command again continues it into its own entry; a run measuring
    differently is refused before it is built; a complete file is not measured again."""
    folder = tmp_path / "set"
    folder.mkdir()
    for name in ("fast_cart", "alive_bonus"):
        (folder / f"{name}.py").write_text((SHIPPED / f"{name}.py").read_text())
    out = tmp_path / "curves.json"

    def cfg(**kw) -> CurvesConfig:
        return CurvesConfig(**{"task": "cartpole", "candidates": str(folder), "num_envs": 16, "n_iters": 3, "seed": 1,
                               "device": "cpu", "out": str(out), "progress": False, "group_size": 3,
                               "ppo": PPOConfig(num_steps_per_env=8, hidden_dims=(16,)), **kw})

    first = measure_curves(cfg(run_dir=str(tmp_path / "g0"), stop_after_s=1e-3))  # stopped early
    assert list(first["curves"]) == ["alive_bonus", "human", "task_metric"]  # the references in the first group
    assert not first["complete"] and first["set"] == ["human", "task_metric", "alive_bonus", "fast_cart"]
    resumed = measure_curves(cfg(run_dir=str(tmp_path / "g0")))  # the same command again continues the group
    assert len(resumed["groups"]) == 1 and resumed["groups"][0]["complete"] and not resumed["complete"]
    assert resumed["groups"][0]["iterations_done"] == 3 and len(resumed["curves"]["human"]["cs"]) == 3
    with pytest.raises(ValueError, match="n_iters"):
        measure_curves(cfg(run_dir=str(tmp_path / "bad"), n_iters=4))
    assert not (tmp_path / "bad").exists()
    assert json.loads(out.read_text()) == resumed  # the refused run changed nothing
    record = measure_curves(cfg(run_dir=str(tmp_path / "g1")))
    assert record["complete"] and set(record["curves"]) == {"human", "task_metric", "alive_bonus", "fast_cart"}
    assert [g["candidates"] for g in record["groups"]] == [["alive_bonus", "human", "task_metric"], ["fast_cart"]]
    assert record["curves"]["human"] == resumed["curves"]["human"]  # the first group's curves kept as measured
    assert record["wall_time_s"] == pytest.approx(sum(g["wall_time_s"] for g in record["groups"]), abs=0.11)
    assert CurveSet(record).cs.shape == (4, 3)
    assert measure_curves(cfg(run_dir=str(tmp_path / "g2"))) == record and not (tmp_path / "g2").exists()


def curve_record(curves: dict[str, list[float]], n_iters: int) -> dict:
    return {"task": "toy", "n_iters": n_iters, "env_steps_per_iter": 10, "human": "human", "sparse": "task_metric",
            "curves": {n: {"cs": c} for n, c in curves.items()}}


def toy_curves(n_iters: int = 200) -> CurveSet:
    x = np.arange(1, n_iters + 1)
    return CurveSet(curve_record({
        "human": list(1.0 - np.exp(-x / 40)),             # reaches ~1
        "fast_plateau": list(0.6 * (1 - np.exp(-x / 5))),
        "slow_best": list(1.2 * (1 - np.exp(-x / 60))),  # ends above the human reward
        "bad": list(0.1 * np.ones(n_iters)),
        "task_metric": list(0.05 * np.ones(n_iters)),    # the sparse baseline
    }, n_iters))


def test_replay_round_robin_accounts_like_the_loop():
    curves = toy_curves()
    run = replay(curves, "round_robin", budget=2.0, seed=0)
    n_steps = 2 * 200 // 2  # budget x n_iters iterations, N = n_iters // 100 = 2 per step
    assert len(run.env_steps) == n_steps and run.env_steps[-1] == 2 * 200 * 10
    assert run.pulls.tolist() == [50, 50, 50, 50]  # the sparse baseline is not a candidate
    # after 100 iterations each, the current policies' scores are the curves at iteration 100
    assert run.score["eval"][-1] == pytest.approx(curves.score_at(curves.names.index("slow_best"), 100))
    assert run.picked["eval"] == "slow_best"


def test_replay_naive_trains_in_turn_and_d3rb_ends_on_the_best():
    curves = toy_curves()
    naive = [replay(curves, "naive", budget=4.0, seed=s) for s in range(8)]
    for r in naive:  # each candidate its full training in turn (100 steps), in an order drawn per seed
        assert sorted(r.pulls.tolist()) == [100, 100, 100, 100]
        assert r.picked["paper"] == "slow_best"  # naive keeps the highest utility seen
    d3rb = [replay(curves, "d3rb", budget=4.0, seed=s) for s in range(8)]
    assert all(r.picked["eval"] == "slow_best" for r in d3rb)
    human = curves.reference("human")
    assert all(math.isfinite(steps_to_level(r, human)) for r in d3rb)  # slow_best passes the human level


def test_steps_to_level():
    from orso_warp.replay import Replay

    run = Replay(np.array([10, 20, 30]), {"eval": np.array([0.1, 0.5, 0.9])}, np.zeros(2), {})
    assert steps_to_level(run, 0.5) == 20 and steps_to_level(run, 1.0) == math.inf


def test_normalised_score_and_ci():
    curves = toy_curves()
    human, sparse = curves.reference("human"), curves.reference("task_metric")
    assert normalised(np.array([human, sparse]), curves) == pytest.approx([1.0, 0.0])
    mean, half = mean_ci(np.array([1.0, 2.0, 3.0, math.nan]))
    assert mean == pytest.approx(2.0) and half == pytest.approx(1.96 * 1.0 / math.sqrt(3))


def test_incomplete_curves_are_refused():
    with pytest.raises(ValueError, match="incomplete"):
        CurveSet(curve_record({"human": [1.0], "task_metric": [0.0, 0.0]}, 2))


def test_report_builds_results_page_from_curve_files(tmp_path):
    """experiments/report.py on a committed-style results folder: tables, ratio and plot for the group."""
    import sys

    sys.path.insert(0, str(Path(__file__).parents[1] / "experiments"))
    import report

    results, docs = tmp_path / "results", tmp_path / "docs"
    (results / "curves").mkdir(parents=True)
    for seed in (0, 1):
        record = toy_curves().record | {"complete": True, "num_envs": 16, "metric": "toy", "wall_time_s": 30.0,
                                        "iterations_done": toy_curves().record["n_iters"],
                                        "provenance": {"device": "CPU test", "date": "d", "commit": "c",
                                                       "versions": {}}}
        record["curves"] = {n: {"cs": list(map(float, c["cs"]))} for n, c in record["curves"].items()}
        (results / "curves" / f"toy_shipped_s{seed}.json").write_text(json.dumps(record))
    report.main(["--seeds", "3", "--results", str(results), "--docs", str(docs)])
    page = (docs / "results.md").read_text()
    assert "## toy: shipped set, 2 curve seed(s), CPU test" in page
    assert "| d3rb |" in page and "naive / ORSO" in page and "| slow_best |" in page
    assert "## The paper's claim on these sets" in page and "| toy | shipped | 2 |" in page  # the summary row
    assert (docs / "results" / "toy_shipped.png").is_file()
    assert "No live runs are committed yet" in page
    assert "the curve run's own rate" in page  # the wall-clock axis, without a live single-mode run

    # live runs naming seed 0's file are checked against the replays of both curve seeds of their set, on the
    # replay's own measure (the arms' best last-step utility), with the final evaluation beside it
    (results / "live").mkdir()

    def live_run(mode: str, best_utility: float, pulls: dict[str, int]) -> dict:
        arms = [{"name": n, "pulls": p, "last_utility": best_utility if n == "slow_best" else 0.1}
                for n, p in pulls.items()]
        return {"curves": str(results / "curves" / "toy_shipped_s0.json"), "selector": "d3rb", "mode": mode,
                "provenance": {"device": "CPU test"},
                "summary": {"task_score": 1.5, "best_candidate": "slow_best", "env_steps": 3 * 200 * 10,
                            "wall_time_s": 6.0, "arms": arms}}

    names = ["human", "fast_plateau", "slow_best", "bad"]
    (results / "live" / "toy_d3rb_split.json").write_text(json.dumps(live_run("split", 1.14, dict.fromkeys(names, 9))))
    single_pulls = {"human": 40, "fast_plateau": 17, "slow_best": 200, "bad": 43}
    (results / "live" / "toy_d3rb_single.json").write_text(json.dumps(live_run("single", 0.3, single_pulls)))
    report.main(["--seeds", "3", "--results", str(results), "--docs", str(docs)])
    lines = (docs / "results.md").read_text().splitlines()
    rows = {c[0]: c for c in ([x.strip() for x in line.strip("|").split("|")] for line in lines
                              if line.startswith("| toy_d3rb_") and "2.5-97.5%" in line)}
    # device, selector / mode, B, curve seeds, live best last-step utility (arm); replay; within?; final evaluation
    assert rows["toy_d3rb_split"][1:6] == ["CPU test", "d3rb / split", "3", "2", "1.14 (slow_best)"]
    assert rows["toy_d3rb_split"][7] == "yes" and rows["toy_d3rb_split"][8] == "1.5 (slow_best)"
    assert rows["toy_d3rb_single"][5] == "0.3 (slow_best)" and rows["toy_d3rb_single"][7] == "no"  # below the replays
    assert "slow_best 1.5 in the final evaluation against 1.14 in its last training step" in "\n".join(lines)
    pulls = [[x.strip() for x in line.strip("|").split("|")] for line in lines
             if line.startswith("| toy_d3rb_single |") and "2.5-97.5%" not in line]
    assert [p[1:3] for p in pulls] == [["human", "40"], ["fast_plateau", "17"], ["slow_best", "200"], ["bad", "43"]]
    assert not any(line.startswith("| toy_d3rb_split |") and "2.5-97.5%" not in line for line in lines)  # single only
    assert "from the live single-mode run toy_d3rb_single.json" in "\n".join(lines)  # now the wall-clock axis's rate


def test_report_ratio_is_a_bound_where_a_method_never_reaches_the_human_level():
    """naive / ORSO env steps: a number where both get there, a bound where one does not within B (it would
    need more than B full trainings), '-' where neither does; the same text in the summary and per set."""
    import math
    import sys

    sys.path.insert(0, str(Path(__file__).parents[1] / "experiments"))
    import report

    b = max(report.BUDGETS)
    assert report.ratio_text(2.0, 4.0) == "0.50"
    assert report.ratio_text(math.inf, 2.0) == f"> {b / 2.0:.2f}"  # naive never: ORSO at least b/2 x sooner
    assert report.ratio_text(2.0, math.inf) == f"< {2.0 / b:.2f}"  # ORSO never: at most 2/b of its steps
    assert report.ratio_text(math.inf, math.inf) == "-"
    assert report.steps_text(math.inf, 0.25) == f"not within B = {b} (25%)"
    assert report.steps_text(1.5, 1.0) == "1.50 (100%)"
