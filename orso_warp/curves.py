"""Learning curves of every candidate of a set, measured once and reused by offline selector replays.

In ``single`` mode an arm's learning depends only on its own PPO iterations (its simulator state is
parked between pulls), so each candidate's curve -- its per-iteration task metric cs_j over one full
training -- can be measured once, and any selector can then be replayed on the recorded curves in
seconds (``replay.py``).

``measure_curves`` trains all K candidates at once: an ordinary ORSO run in ``split`` mode with K
blocks of ``num_envs`` worlds each (K x num_envs worlds in one batch) and the round-robin selector,
so every arm holds its own block of num_envs slots in every iteration: K independent full trainings,
each what the candidate would get alone on num_envs worlds (the worlds and the arms' learners never
interact). Being a run folder, it resumes with ``--resume`` and stops cleanly before a wall-clock
limit (``stop_after_s``), so a long measurement runs as several GPU jobs. Its compact result -- every
arm's cs_j per iteration, with the run's provenance -- is a small JSON meant to be committed under
``experiments/results/``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from orso_warp.candidates import candidate_files, metric_candidate_code
from orso_warp.config import CurvesConfig, OrsoConfig
from orso_warp.run_dir import RunDir, atomic_write_json, json_safe
from orso_warp.task import get_task

log = logging.getLogger(__name__)

HUMAN, SPARSE = "human", "task_metric"
"""Names of the two reference candidates a curve set carries (human-normalised score needs both)."""


def curve_set_folder(cfg: CurvesConfig, rd: RunDir) -> Path:
    """The candidates to measure, in the run folder: the set plus the human and sparse references."""
    task = get_task(cfg.task)
    src = Path(cfg.candidates) if cfg.candidates else task.candidates_dir
    folder = rd.path / "curve_set"
    folder.mkdir(parents=True, exist_ok=True)
    for p in candidate_files(src):
        (folder / p.name).write_text(p.read_text())
    if not (folder / f"{HUMAN}.py").is_file():
        (folder / f"{HUMAN}.py").write_text(task.human_reward.read_text())
    (folder / f"{SPARSE}.py").write_text(metric_candidate_code(task))
    return folder


def orso_config(cfg: CurvesConfig, folder: Path, num_candidates: int, run_dir: str) -> OrsoConfig:
    """The ORSO run that measures the curves: split, one block of num_envs per candidate, round robin."""
    return OrsoConfig(task=cfg.task, candidates=str(folder), selector="round_robin", mode="split",
                      num_blocks=num_candidates, num_envs=num_candidates * cfg.num_envs, n_iters=cfg.n_iters,
                      budget=1.0, iters_per_step=1, device=cfg.device, seed=cfg.seed, run_dir=run_dir,
                      record_episodes=0, ppo=cfg.ppo, bank="batched", progress=cfg.progress,
                      stop_after_s=cfg.stop_after_s)


def result(run) -> dict:
    """The compact record of a (possibly partial) measurement: every arm's cs_j per iteration."""
    cfg = run.cfg
    per_arm = cfg.num_envs // cfg.num_blocks
    prov = json.loads(run.rd.provenance.read_text()) if run.rd.provenance.is_file() else None
    return {
        "task": run.task.name,
        "metric": run.task.metric_doc,
        "metric_reduction": run.task.metric_reduction,
        "num_envs": per_arm,
        "n_iters": cfg.n_iters,
        "env_steps_per_iter": per_arm * cfg.ppo.num_steps_per_env,
        "seed": cfg.seed,
        "ppo": cfg.ppo.to_dict(),
        "learner_precision": cfg.learner_precision,  # files without it: fp32 (before tf32 became the default)
        "human": HUMAN,
        "sparse": SPARSE,
        "complete": run.total_env_steps >= run.budget_env_steps,
        "iterations_done": min(len(a.curve) for a in run.arms.stats),
        "wall_time_s": round(run.wall_time, 1),
        "provenance": prov,
        "curves": {a.name: {"cs": [None if v != v else float(f"{v:.5g}") for _, v in a.curve],
                            "quarantined": a.quarantined, "unstable_worlds": a.unstable}
                   for a in run.arms.stats},
    }


def default_out(cfg: CurvesConfig) -> Path:
    name = Path(cfg.candidates).name if cfg.candidates else "shipped"
    return Path("experiments/results/curves") / f"{get_task(cfg.task).name}_{name}_s{cfg.seed}.json"


def measure_curves(cfg: CurvesConfig, resume: str | None = None) -> dict:
    """Measure (or continue measuring) a curve set; writes and returns the result JSON's content."""
    from orso_warp.orso import Orso

    if resume:
        run = Orso.resume(resume, stop_after_s=cfg.stop_after_s, progress=cfg.progress)
        out = Path(json.loads((run.rd.path / "curves.json").read_text())["out"])
    else:
        rd = RunDir(cfg.run_dir or f"runs/curves-{get_task(cfg.task).name}-s{cfg.seed}")
        if rd.exists():  # before the set is written into it
            raise FileExistsError(f"{rd.path} already holds a run; use --resume or another --run-dir")
        folder = curve_set_folder(cfg, rd.create())
        out = Path(cfg.out) if cfg.out else default_out(cfg)
        atomic_write_json(rd.path / "curves.json", {"out": str(out.resolve())})  # before the run is started
        run = Orso(orso_config(cfg, folder, len(candidate_files(folder)), str(rd.path)), rd)
    try:
        run.run()
        record = json_safe(result(run))  # as the file holds it (lists, null for NaN)
    finally:
        run.close()
    atomic_write_json(out, record)
    log.info("curves of %d candidates, %d/%s iterations: %s", len(record["curves"]), record["iterations_done"],
             record["n_iters"], out)
    return record


__all__ = ["HUMAN", "SPARSE", "CurvesConfig", "measure_curves", "result"]
