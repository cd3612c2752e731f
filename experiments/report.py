"""docs/results.md from the committed results: recorded learning curves, selectors replayed on them,
and live ORSO runs that check the replay.

    python experiments/report.py                 # reads experiments/results/, writes docs/results.md + plots
    python experiments/report.py --seeds 50      # replay seeds per curve seed (default 30)

Inputs (each with its card, commit, versions and date inside):
- ``experiments/results/curves/<task>_<set>_s<seed>.json``: ``orso-warp curves`` (every candidate of a set
  trained to n_iters on its own num_envs worlds; per-iteration task metric of each);
- ``experiments/results/live/<task>_<name>.json``: the summary, per-step env steps and chosen arms of a live
  ORSO run on the same candidates (``experiments/live_run.py``);
- ``experiments/results/before_after/<task>_<label>.json``: one human-reward training's utility curve on a
  given tree (``experiments/before_after.py``: issue 21's before/after, issue 18's stock vs batched bank).
Never mixes CPU and GPU curves in one comparison: curve files are grouped by (task, set, device).
"""

from __future__ import annotations

import argparse
import json
import math
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from orso_warp.replay import CurveSet, final_score, mean_ci, normalised, replay, steps_to_level  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results"
DOCS = ROOT / "docs"
METHODS = ("naive", "d3rb", "ed2rb", "exp3", "ucb", "etc", "eps_greedy", "round_robin")
BUDGETS = (1, 3, 5)
REFERENCES = {
    "ant": "For scale: gymnasium's Ant-v4 (the same morphology and 0.05 s control step) scores about 5000-6000 "
           "per 1000-step episode for CleanRL's TD3 and SAC after 1 M steps (huggingface.co/sdpkjc/"
           "Ant-v4-td3_continuous_action-seed3: 5089 ± 106; .../Ant-v4-sac_continuous_action-seed3: 6007 ± 152); its "
           "reward per step is the forward velocity + 1 (healthy) - the action cost (~0.5), so those policies run "
           "at roughly 4-5 m/s, the speed the human reward reaches here.",
    "cartpole": "For scale: 500 is the episode's length (10 s), the most a policy can score; Isaac Lab's cartpole "
                "reaches it in 150 iterations of 4096 worlds, the n_iters used here.",
    "humanoid": "For scale: gymnasium's Humanoid-v4 (the same morphology and 0.015 s control step, 17 torques in "
                "[-0.4, 0.4]) scores 5742 ± 32 per 1000-step episode for CleanRL's SAC "
                "(huggingface.co/sdpkjc/Humanoid-v4-sac_continuous_action-"
                "seed5) and 529-664 for its PPO (.../Humanoid-v4-ppo_fix_continuous_action-seed5, -seed3: it falls); "
                "the reward per step is 1.25 x the forward velocity + 5 (healthy) - the action cost (at most 0.27), "
                "so that SAC policy moves forward at roughly 0.6-0.8 m/s.",
}


def load_groups(results: Path) -> dict[tuple[str, str, str], list[tuple[Path, CurveSet]]]:
    """(task, set, device) -> complete curve sets, one per seed."""
    groups: dict[tuple[str, str, str], list[tuple[Path, CurveSet]]] = defaultdict(list)
    for path in sorted((results / "curves").glob("*.json")):
        record = json.loads(path.read_text())
        if not record.get("complete"):
            have = f", {len(record['curves'])} of {len(record['set'])} candidates" if "set" in record else ""
            print(f"[report] skipping incomplete {path.name} ({record.get('iterations_done')}/{record['n_iters']}"
                  f" iterations{have})")
            continue
        device = (record.get("provenance") or {}).get("device", "unknown")
        set_name = path.stem.rsplit("_s", 1)[0].split("_", 1)[1] if "_" in path.stem else path.stem
        groups[record["task"], set_name, device].append((path, CurveSet(record)))
    return groups


def replays(curve_sets: list[CurveSet], method: str, budget: float, seeds: int) -> list[tuple[CurveSet, object]]:
    return [(cs, replay(cs, method, budget, seed=s)) for cs in curve_sets for s in range(seeds)]


def on_grid(run, grid: np.ndarray) -> np.ndarray:
    """The picked arm's score at each env-step count of ``grid`` (the latest step at or before it)."""
    i = np.searchsorted(run.env_steps, grid, side="right") - 1
    return np.where(i >= 0, run.score["eval"][np.clip(i, 0, None)], np.nan)


def seconds_per_env_step(task: str, device: str, results: Path, first: CurveSet) -> tuple[float, str]:
    """Wall-clock of single-mode selection per env step on this card, and where the figure comes from.

    In single mode every selection step trains one arm on the whole batch, so ORSO and naive pay the same per
    env step; a live single-mode run on the same task and card measures it, switches and evaluation included.
    Without one, the curve run's own rate stands in (K arms side by side on K times the worlds: a faster
    rate than one arm on one block's worlds, so the axis then flatters every method alike)."""
    for path in sorted((results / "live").glob(f"{task}_*.json")):
        live = json.loads(path.read_text())
        if live["mode"] == "single" and live["provenance"]["device"] == device:
            summ = live["summary"]
            return summ["wall_time_s"] / summ["env_steps"], f"the live single-mode run {path.name}"
    rec = first.record
    steps = rec["iterations_done"] * rec["env_steps_per_iter"] * len(rec["curves"])
    return rec["wall_time_s"] / steps, "the curve run's own rate (no live single-mode run on this card)"


def group_report(key, entries, seeds: int, plot_dir: Path, docs: Path, results: Path) -> tuple[str, str]:
    """The group's section, and its row of the summary table (``SUMMARY_HEADER``)."""
    task, set_name, device = key
    sets = [cs for _, cs in entries]
    first = sets[0]
    n_iters, per_iter = first.n_iters, first.env_steps_per_iter
    full = n_iters * per_iter  # env steps of one full training
    human = np.array([cs.reference(first.record["human"]) for cs in sets])
    sparse = np.array([cs.reference(first.record["sparse"]) for cs in sets])
    grid = np.linspace(0, max(BUDGETS) * full, 101)[1:]
    lines = [f"## {task}: {set_name} set, {len(sets)} curve seed(s), {device}", ""]
    prov = first.record.get("provenance") or {}
    lines += [f"Curves: {', '.join(p.name for p, _ in entries)}; {len(first.names) - 1} candidates plus the "
              f"task metric alone; n_iters {n_iters}, {first.record['num_envs']} worlds per candidate "
              f"({per_iter:,} env steps per iteration). Measured {prov.get('date')} at commit "
              f"{prov.get('commit')} on {device}; versions {prov.get('versions')}.", ""]
    gap = abs(np.mean(human) - np.mean(sparse))
    ill = gap < 0.1 * max(abs(np.mean(human)), 1e-9) or np.mean(sparse) >= np.mean(human)
    lines += [f"Human reward's final score {np.mean(human):.4g} (seeds: {', '.join(f'{h:.4g}' for h in human)}); "
              f"task metric alone (\"no design\", sparse) {np.mean(sparse):.4g} (seeds: "
              f"{', '.join(f'{v:.4g}' for v in sparse)}). Human-normalised score = "
              "(score - sparse) / |human - sparse|, per curve seed."
              + (" **On this set the normalisation is ill-conditioned**: the task metric alone trains about as "
                 "well as the human reward or better, so |human - sparse| is small and normalised numbers swing "
                 "widely; read the raw task scores." if ill else ""), ""]

    # Score vs env steps, every method, replayed; plus the two references trained alone.
    fig, ax = plt.subplots(figsize=(9, 5))
    table, raw_table, ratio_rows = [], [], []
    by_method, at_b, to_level = {}, {}, {}
    for m in METHODS:
        runs = replays(sets, m, max(BUDGETS), seeds)
        by_method[m] = runs
        y = np.array([on_grid(r, grid) for _, r in runs])
        mean = np.nanmean(y, axis=0)
        half = 1.96 * np.nanstd(y, axis=0, ddof=1) / math.sqrt(max(1, len(y)))
        ax.plot(grid / full, mean, label=m, lw=2 if m in ("d3rb", "naive") else 1)
        ax.fill_between(grid / full, mean - half, mean + half, alpha=0.15)
        cells, raw_cells = [], []
        for b in BUDGETS:
            raw = np.array([on_grid(r, np.array([b * full]))[0] for _, r in runs])
            col = np.array([normalised(np.array([v]), cs)[0] for (cs, _), v in zip(runs, raw)])
            mu, h = mean_ci(col)
            cells.append(f"{mu:.2f} ± {h:.2f}")
            at_b[m, b] = mu, h = mean_ci(raw)
            raw_cells.append(f"{mu:.4g} ± {h:.2g}")
        table.append(f"| {m} | " + " | ".join(cells) + " |")
        raw_table.append(f"| {m} | " + " | ".join(raw_cells) + " |")
    for name, label in ((first.record["human"], "human reward alone"), (first.record["sparse"], "task metric alone")):
        ys = np.array([[cs.score_at(cs.names.index(name), int(g // per_iter)) for g in grid] for cs in sets])
        ax.plot(grid / full, ys.mean(0), "--", label=label)
    ax.axhline(np.mean(human), color="k", lw=0.5)
    ax.set_xlabel("env steps, in full trainings (n_iters x worlds x rollout)")
    sec_per_step, sec_source = seconds_per_env_step(task, device, results, first)
    wall = ax.secondary_xaxis("top", functions=(lambda x: x * full * sec_per_step, lambda t: t / (full * sec_per_step)))
    wall.set_xlabel(f"wall-clock on {device}, s (single mode)", fontsize=8)
    ax.set_ylabel(f"task score of the picked arm ({first.record.get('metric', '')[:40]})")
    ax.set_title(f"{task} ({set_name}, {device}): replayed selection, mean, 95% CI")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    plot = plot_dir / f"{task}_{set_name}.png"
    fig.savefig(plot, dpi=110)
    plt.close(fig)
    if task in REFERENCES:
        lines += [REFERENCES[task], ""]
    lines += [f"![{task}]({plot.relative_to(docs)})", "",
              f"Top axis: wall-clock of single-mode selection on {device} at {1 / sec_per_step / 1e6:.2f} M env-steps/s, "
              f"from {sec_source}; one full training takes {full * sec_per_step:.0f} s there.", ""]
    header = ["| method | " + " | ".join(f"B = {b}" for b in BUDGETS) + " |", "|---|" + "---|" * len(BUDGETS)]
    lines += [f"Task score ({first.record.get('metric', 'task metric')}) of the picked arm (the final evaluation's "
              f"pick) at budget B full trainings, mean ± 95% CI over {seeds} replay seeds x {len(sets)} curve "
              f"seed(s); the human reward alone reaches {np.mean(human):.4g} in one full training:", ""]
    lines += header + raw_table + [""]
    if np.all(np.isclose(human, sparse)):  # (score - sparse) / |human - sparse| divides by zero on every seed
        lines += ["No human-normalised scores: the task metric alone scores what the human reward does on every "
                  "curve seed, so the normalisation is undefined; every candidate of such a set is a good reward "
                  "and selection cannot be told apart from luck on it.", ""]
    else:
        lines += ["The same, human-normalised:", ""] + header + table + [""]

    # Env steps to human level, ORSO (D3RB) vs naive.
    for m in ("d3rb", "ed2rb"):
        s_m = np.array([steps_to_level(r, cs.reference(cs.record["human"])) for cs, r in by_method[m]])
        s_n = np.array([steps_to_level(r, cs.reference(cs.record["human"])) for cs, r in by_method["naive"]])
        reached_m, reached_n = np.isfinite(s_m).mean(), np.isfinite(s_n).mean()
        med_m, med_n = np.median(s_m), np.median(s_n)
        to_level[m], to_level["naive"] = (med_m / full, reached_m), (med_n / full, reached_n)
        ratio_rows.append(f"| {m} | {steps_text(*to_level[m])} | {steps_text(*to_level['naive'])} | "
                          f"{ratio_text(to_level['naive'][0], to_level[m][0])} |")
    lines += ["Env steps until the picked arm reaches the human reward's final score, median in full "
              f"trainings (share of runs that reach it within B = {max(BUDGETS)}):", "",
              "| ORSO selector | ORSO | naive | naive / ORSO |", "|---|---|---|---|"] + ratio_rows + [""]

    # The candidates: final score per candidate, and how often D3RB picked it.
    picks = defaultdict(int)
    for _, r in by_method["d3rb"]:
        picks[r.picked["eval"]] += 1
    rows, near_human = [], 0
    for k, name in enumerate(first.names):
        finals = np.array([final_score(list(cs.cs[k])) for cs in sets])
        if name not in (first.record["human"], first.record["sparse"]):
            near_human += bool(np.mean(finals) >= np.mean(human) - 0.1 * abs(np.mean(human)))
        mu, h = mean_ci(finals) if len(finals) > 1 else (float(finals[0]), math.nan)
        pick = picks.get(name, 0) / max(1, len(by_method["d3rb"]))
        rows.append((mu, f"| {name} | {mu:.4g}" + ("" if math.isnan(h) else f" ± {h:.2g}") + f" | {pick:.0%} |"))
    lines += [f"Each candidate's final score (mean of its last 10 iterations) and how often D3RB (B = {max(BUDGETS)}) "
              "picked it:", "", "| candidate | final task score | D3RB's pick |", "|---|---|---|"]
    lines += [r for _, r in sorted(rows, key=lambda t: -t[0] if math.isfinite(t[0]) else math.inf)] + [""]
    # Trainings that reached a good score and lost it again (a final score well below the curve's best).
    late = []
    good = 0.5 * max(final_score(list(c)) for cs in sets for c in cs.cs)  # "a good score": half the best final
    for (path, cs) in entries:
        for k, name in enumerate(cs.names):
            c = cs.cs[k]
            means = [np.nanmean(c[max(0, i - 10) : i]) for i in range(10, len(c) + 1)]
            peak, end = max(means), means[-1]
            if peak > good and end < 0.8 * peak:
                late.append(f"{name} in {path.name} peaked at {peak:.4g} and ended at {end:.4g}")
    if late:
        lines += ["Trainings that lost a good score again before n_iters (PPO unlearning; the final-evaluation rule "
                  "scores the policy the arm ends with): " + "; ".join(late) + ".", ""]

    b = max(BUDGETS)
    summary = (f"| {task} | {set_name} | {len(sets)} | {np.mean(human):.4g} | {np.mean(sparse):.4g} | "
               f"{at_b['d3rb', b][0]:.4g} | {at_b['naive', b][0]:.4g} | {steps_text(*to_level['d3rb'])} | "
               f"{steps_text(*to_level['naive'])} | {ratio_text(to_level['naive'][0], to_level['d3rb'][0])} | "
               f"{near_human} of {len(first.names) - 2} |")
    return "\n".join(lines), summary


def steps_text(median: float, reached: float) -> str:
    """Median env steps to the human level in full trainings (inf: the median run never got there)."""
    return f"{median:.2f} ({reached:.0%})" if math.isfinite(median) else f"not within B = {max(BUDGETS)} ({reached:.0%})"


def ratio_text(naive: float, orso: float) -> str:
    """naive / ORSO env steps to the human level; where one never gets there within B, a bound (it needs more than B)."""
    b = max(BUDGETS)
    if math.isfinite(naive) and math.isfinite(orso):
        return f"{naive / orso:.2f}"
    if math.isfinite(orso):
        return f"> {b / orso:.2f}"
    if math.isfinite(naive):
        return f"< {naive / b:.2f}"
    return "-"


SUMMARY_HEADER = [
    f"| task | set | curve seeds | human reward alone | task metric alone | D3RB at B = {max(BUDGETS)} | naive at "
    f"B = {max(BUDGETS)} | "
    "D3RB: env steps to human level | naive: env steps to human level | naive / D3RB | candidates within 10% of "
    "the human reward |",
    "|---|---|---|---|---|---|---|---|---|---|---|",
]


def _finite_or(value: float | None, default: float) -> float:
    return value if value is not None and math.isfinite(value) else default


def live_report(results: Path, groups: dict) -> str:
    """Live ORSO runs next to the replay of the same selector on the same candidates' curves: every curve seed
    of the live run's set (a live run trains its arms afresh, so the spread between curve seeds, not only
    between replay seeds, is the noise it is to be within).

    The replay scores an arm by its training rollouts' task metric (the curves hold nothing else), so the
    live run is checked on the same measure: the highest last-step utility of its arms. Its final evaluation
    (deterministic policies on fresh episodes, ``evaluation.py``) is shown beside it, not compared."""
    files = sorted((results / "live").glob("*.json"))
    if not files:
        return "## Replay vs live\n\nNo live runs are committed yet (`experiments/live_run.py` on a GPU).\n"
    lines = ["## Replay vs live", "", "The replay column pools 50 replay seeds on each complete curve seed of the live "
             "run's set (same task, set and card as the curve file the run names), each replayed for the live "
             "run's env steps (counted in full trainings of one arm: a split run's budget B trains all its blocks "
             "for B x n_iters iterations). A replay scores the picked arm by its training rollouts' task metric "
             "(the mean over its last 10 iterations: the curves hold nothing else), so the live run is checked on "
             "the same measure, its arms' best last-step utility (the loop's weighted mean over that step's iterations). "
             "The live run's final evaluation (each arm's policy acting deterministically, its mean action, on fresh "
             "episodes: the score a run reports) is shown beside it; the replay cannot predict it.", "",
             "| run | device | selector / mode | env steps (full trainings) | curve seeds | live: best last-step "
             "utility (arm) | replay: mean ± 95% CI | within? | live final evaluation (arm) |",
             "|---|---|---|---|---|---|---|---|---|"]
    pull_rows, gaps = [], []
    for path in files:
        live = json.loads(path.read_text())
        summ = live["summary"]
        if "arms" not in summ or "best_candidate" not in summ:
            raise SystemExit(f"{path}: its summary lacks 'arms' or 'best_candidate' (what experiments/live_run.py "
                             "writes): not a live run's result file")
        curves_path = ROOT / live["curves"]
        sets = next(([cs for _, cs in entries] for entries in groups.values()
                     if any(p.resolve() == curves_path.resolve() for p, _ in entries)), None)
        if sets is None:
            lines.append(f"| {path.stem} | | | | | | curves {live['curves']} missing or incomplete | | "
                         f"{summ['task_score']:.4g} ({summ['best_candidate']}) |")
            continue
        b = summ["env_steps"] / (sets[0].n_iters * sets[0].env_steps_per_iter)
        runs = replays(sets, live["selector"], b, seeds=50)
        finals = np.array([r.score["eval"][-1] for _, r in runs])
        mu, h = mean_ci(finals)
        lo, hi = np.percentile(finals, [2.5, 97.5])
        arms = {a["name"]: a for a in summ["arms"]}
        best = max(arms.values(), key=lambda a: _finite_or(a["last_utility"], -math.inf))
        trained = _finite_or(best["last_utility"], math.nan)  # NaN: no arm has a finite utility (all quarantined)
        lines.append(f"| {path.stem} | {live['provenance']['device']} | {live['selector']} / {live['mode']} | "
                     f"{b:.3g} | {len(sets)} | {trained:.4g} ({best['name']}) | {mu:.4g} ± {h:.2g} (2.5-97.5%: "
                     f"{lo:.4g}-{hi:.4g}) | {'yes' if lo <= trained <= hi else 'no'} | {summ['task_score']:.4g} "
                     f"({summ['best_candidate']}) |")
        evaluated = _finite_or(arms.get(summ["best_candidate"], {}).get("last_utility"), math.nan)  # in training
        if math.isfinite(evaluated):
            gaps.append(f"{path.stem}: {summ['best_candidate']} {summ['task_score']:.4g} in the final evaluation "
                        f"against {evaluated:.4g} in its last training step")
        if live["mode"] == "single":  # a replay's pulls are single-mode selection steps, as the live run's are
            names = [n for n in sets[0].names if n != sets[0].record.get("sparse")]
            pulls = np.array([r.pulls for _, r in runs])  # (runs, K), in `names` order
            for k, name in enumerate(names):
                p_lo, p_hi = np.percentile(pulls[:, k], [2.5, 97.5])
                live_pulls = arms[name]["pulls"] if name in arms else "-"
                pull_rows.append(f"| {path.stem} | {name} | {live_pulls} | {pulls[:, k].mean():.1f} "
                                 f"({p_lo:.0f}-{p_hi:.0f}) |")
    if gaps:
        lines += ["", "Final evaluation against training: " + "; ".join(gaps) + "."]
    if pull_rows:
        lines += ["", "Where the selection steps went (single mode): each arm's pulls in the live run and in the "
                  "replays above (mean, 2.5-97.5%).", "", "| run | arm | live pulls | replay pulls |",
                  "|---|---|---|---|", *pull_rows]
    return "\n".join(lines) + "\n"


def before_after_report(results: Path, plot_dir: Path, docs: Path, curve_tasks: set[str]) -> str:
    """Human-reward curves of one task on two trees (or two banks), compared at the env steps both reached."""
    files = sorted((results / "before_after").glob("*.json"))
    if not files:
        return ""
    by_task: dict[str, list[dict]] = defaultdict(list)
    for path in files:
        by_task[json.loads(path.read_text())["task"]].append(json.loads(path.read_text()))
    lines = ["## Before / after: the human reward's learning curve on two versions of the code", "",
             "`experiments/before_after.py` trains the task's human reward alone (`--baseline human`, batched bank "
             "with fp32 learners unless named) on whichever tree is on PYTHONPATH; *before* is the tree before issue 21's changes "
             "(commit dab63b1: joint order, projected gravity, the metric over every stable control step), *after* "
             "the commit named in each file. The curve is each selection step's utility (m/s toward the target). "
             "The runs shared the card with each other (learning curves, not timings) and most were cut at a time "
             "box, so they are compared at the largest env-step count every run of the task reached. Before the change "
             "the metric averaged finished episodes only, so early points of the two are not the same measure.", "",
             "| task | run | commit | card | learners | env steps reached | utility at the task's common env steps "
             "(mean of the last 3 steps up to there) | utility at the run's last steps (same mean) |",
             "|---|---|---|---|---|---|---|---|"]
    for task, runs in sorted(by_task.items()):
        common = min(r["curve"][-1][0] for r in runs)
        fig, ax = plt.subplots(figsize=(6, 3.2))
        for r in sorted(runs, key=lambda r: r["label"]):
            steps, util = np.array([c[0] for c in r["curve"]]), np.array([np.nan if c[1] is None else c[1]
                                                                          for c in r["curve"]])
            upto = util[steps <= common]
            learner = (r["bank"] + (", tf32" if r.get("learner_precision", "fp32") == "tf32" else "")
                       + (", compiled" if r.get("learner_compile") else ""))
            ax.plot(steps / 1e6, util, label=f"{r['label']} ({r['commit'][:7]}, {learner})")
            lines.append(f"| {task} | {r['label']} | {r['commit'][:7]} | {r['provenance']['device']} | {learner} | "
                         f"{steps[-1] / 1e6:.1f} M "
                         f"(of {r['n_iters'] * r['num_envs'] * 24 / 1e6:.1f} M) | {np.nanmean(upto[-3:]):.3g} at "
                         f"{common / 1e6:.1f} M | {np.nanmean(util[-3:]):.3g} |")
        ax.axvline(common / 1e6, color="gray", lw=0.8, ls=":")
        ax.set_xlabel("env steps (M)")
        ax.set_ylabel("utility (m/s toward the target)")
        ax.set_title(f"{task}: human reward, before / after", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        plot = plot_dir / f"{task}_before_after.png"
        fig.savefig(plot, dpi=110)
        plt.close(fig)
        lines.append(f"| | ![{task}]({plot.relative_to(docs)}) | | | | | | |")
    lines += ["", "Each file has its card, date and versions."]
    # a task with no curve set here has its reference figure nowhere else in the report
    for task in sorted(by_task):
        if task in REFERENCES and task not in curve_tasks:
            lines += ["", f"{task}: {REFERENCES[task]}"]
    return "\n".join(lines + [""])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=30, help="replay seeds per curve seed")
    ap.add_argument("--results", type=Path, default=RESULTS)
    ap.add_argument("--docs", type=Path, default=DOCS)
    args = ap.parse_args(argv)
    plot_dir = args.docs / "results"
    plot_dir.mkdir(parents=True, exist_ok=True)
    groups = load_groups(args.results)
    parts = ["# Results: reward selection on recorded learning curves", "",
             "Generated by `python experiments/report.py` from the files under `experiments/results/` (each "
             "carries its card, commit, package versions and date). Selectors are replayed on the recorded "
             "curves with the ORSO loop's own rules (`orso_warp/replay.py`: single mode, budget B x n_iters, "
             "N = n_iters // 100 iterations per step, wacs utilities, the final-evaluation best-arm rule); the "
             "live runs below check that replay and the real loop agree.", ""]
    if not groups:
        parts += ["No complete curve set is committed yet: see `orso-warp curves` and docs/benchmarks.md.", ""]
    sections, summary = [], []
    for key, entries in sorted(groups.items()):
        text, row = group_report(key, entries, args.seeds, plot_dir, args.docs, args.results)
        sections.append(text)
        summary.append(row)
    if summary:
        parts += ["## The paper's claim on these sets", "",
                  "ORSO's claim (D3RB reaches the human reward's level in under half the env steps of naive "
                  "selection) holds on a set where naive / D3RB >= 2 below. Env steps in full trainings (n_iters x "
                  f"worlds x rollout), median over replays, with the share of replays that get there within B = {max(BUDGETS)}; "
                  "scores are the picked arm's task score, mean over replays. The last column counts the set's "
                  "candidates (the human and the task-metric references aside) whose final score is within 10% "
                  "of the human reward's: where most candidates are good rewards, spreading compute over them "
                  "costs more than it finds. Each set's section below has the curves, the CIs and the other "
                  "selectors.", ""]
        parts += SUMMARY_HEADER + summary + [""]
    parts += sections
    parts.append(live_report(args.results, groups))
    parts.append(before_after_report(args.results, plot_dir, args.docs, {key[0] for key in groups}))
    (args.docs / "results.md").write_text("\n".join(parts))
    print(f"wrote {args.docs / 'results.md'} ({len(groups)} curve groups)")


if __name__ == "__main__":
    main()
