"""Learning curves of every candidate of a set, measured once and reused by offline selector replays.

In ``single`` mode an arm's learning depends only on its own PPO iterations (its simulator state is
parked between pulls), so each candidate's curve -- its per-iteration task metric cs_j over one full
training -- can be measured once, and any selector can then be replayed on the recorded curves in
seconds (``replay.py``).

``measure_curves`` trains all K candidates at once: an ordinary ORSO run in ``split`` mode with K
blocks of ``num_envs`` worlds each (K x num_envs worlds in one batch) and the round-robin selector,
so every arm holds its own block of num_envs slots in every iteration: K independent full trainings,
each what the candidate would get alone on num_envs worlds (the worlds and the arms' learners never
interact). Being a run folder, it continues when its command is run again (or with ``--resume``) and
stops cleanly before a wall-clock limit (``stop_after_s``), so a long measurement runs as several GPU
jobs. Its compact result -- every arm's cs_j per iteration, with the run's provenance -- is a small JSON
meant to be committed under ``experiments/results/``.

A set too long for one GPU job (or one machine: a lost machine loses its run folder) is measured in
groups (``group_size``): each run trains the next few candidates the result file lacks and adds their
curves to it, so every job continues from the committed file. The file lists its groups (candidates,
iterations, wall time, provenance); it is ``complete`` once every candidate of the set is in a complete
group. Groups of one file must match in task, seed, iterations, worlds, PPO settings and card. Each
group has its own run folder (runs/curves-<task>-<set>-s<seed>-<first candidate>; a whole set's:
runs/curves-<task>-<set>-s<seed>); running the same command again after a stop or a kill continues the
unfinished run there.
"""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

from orso_warp.candidates import candidate_files, metric_candidate_code
from orso_warp.config import CurvesConfig, OrsoConfig
from orso_warp.run_dir import RunDir, atomic_write_json, json_safe
from orso_warp.task import get_task

log = logging.getLogger(__name__)

HUMAN, SPARSE = "human", "task_metric"
"""Names of the two reference candidates a curve set carries (human-normalised score needs both)."""


def set_names(cfg: CurvesConfig) -> list[str]:
    """Every candidate the set's curves cover: the two references, then the set's own, in name order."""
    task = get_task(cfg.task)
    src = Path(cfg.candidates) if cfg.candidates else task.candidates_dir
    return [HUMAN, SPARSE] + sorted(p.stem for p in candidate_files(src) if p.stem not in (HUMAN, SPARSE))


def curve_set_folder(cfg: CurvesConfig, rd: RunDir, names: list[str] | None = None) -> Path:
    """The candidates to measure (``names``, default all), in the run folder: the set's candidates plus
    the human and sparse references."""
    task = get_task(cfg.task)
    src = Path(cfg.candidates) if cfg.candidates else task.candidates_dir
    wanted = set(set_names(cfg) if names is None else names)
    folder = rd.path / "curve_set"
    folder.mkdir(parents=True, exist_ok=True)
    for p in candidate_files(src):
        if p.stem in wanted:
            (folder / p.name).write_text(p.read_text())
    if HUMAN in wanted and not (folder / f"{HUMAN}.py").is_file():
        (folder / f"{HUMAN}.py").write_text(task.human_reward.read_text())
    if SPARSE in wanted:
        (folder / f"{SPARSE}.py").write_text(metric_candidate_code(task))
    return folder


def orso_config(cfg: CurvesConfig, folder: Path, num_candidates: int, run_dir: str) -> OrsoConfig:
    """The ORSO run that measures the curves: split, one block of num_envs per candidate, round robin. Its
    learners as every committed curve file was measured (TF32, eager; eager rewards), not the device's
    defaults: a file's groups, measured over several sessions, must share them (``MATCHING``)."""
    return OrsoConfig(task=cfg.task, candidates=str(folder), selector="round_robin", mode="split",
                      num_blocks=num_candidates, num_envs=num_candidates * cfg.num_envs, n_iters=cfg.n_iters,
                      budget=1.0, iters_per_step=1, device=cfg.device, seed=cfg.seed, run_dir=run_dir,
                      record_episodes=0, ppo=cfg.ppo, bank="batched", progress=cfg.progress,
                      stop_after_s=cfg.stop_after_s, learner_precision="tf32", learner_compile=False,
                      reward_compile=False)


def result(run) -> dict:
    """The compact record of a (possibly partial) measurement: every arm's cs_j per iteration."""
    prov = json.loads(run.rd.provenance.read_text()) if run.rd.provenance.is_file() else None
    what = {"task": run.task.name, "metric": run.task.metric_doc, "metric_reduction": run.task.metric_reduction}
    how = settings(run.cfg)  # files without learner_precision: fp32 (before tf32 became the default)
    return what | how | {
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


def set_label(cfg: CurvesConfig) -> str:
    """The set's name in file names: "shipped", or its folder's name less a leading "<task>_"."""
    task = get_task(cfg.task).name
    return Path(cfg.candidates).name.removeprefix(f"{task}_") if cfg.candidates else "shipped"


def default_out(cfg: CurvesConfig) -> Path:
    return Path("experiments/results/curves") / f"{get_task(cfg.task).name}_{set_label(cfg)}_s{cfg.seed}.json"


def default_run_dir(cfg: CurvesConfig, group: list[str] | None) -> Path:
    """runs/curves-<task>-<set>-s<seed>, and for a group -<its first candidate> (one folder per group)."""
    base = f"runs/curves-{get_task(cfg.task).name}-{set_label(cfg)}-s{cfg.seed}"
    return Path(base + (f"-{group[0]}" if group else ""))


def unfinished_run_of(rd: RunDir, out: Path, group: list[str]) -> bool:
    """Whether ``rd`` holds an interrupted measurement of these very candidates (a group, or the whole set)
    into this very file (running the same command again then continues it)."""
    meta = _read(rd.path / "curves.json")
    if meta is None or meta.get("out") != str(out.resolve()):
        return False
    ran = meta.get("group") or sorted(p.stem for p in candidate_files(rd.path / "curve_set"))
    return sorted(ran) == sorted(group)


MATCHING = ("task", "seed", "n_iters", "num_envs", "env_steps_per_iter", "ppo", "learner_precision")
"""What the groups of one curve file share (and the card, in each group's provenance)."""


def differing(a: dict, b: dict) -> list[str]:
    """The ``MATCHING`` fields in which two measurements' records (or settings) differ."""
    return [k for k in MATCHING if a.get(k) != b.get(k)]


def groups_of(record: dict) -> list[dict]:
    """The measurement runs a curve file holds (a file written before groups existed is one run)."""
    if "groups" in record:
        return record["groups"]
    return [{"candidates": list(record["curves"]), "complete": record["complete"],
             "iterations_done": record["iterations_done"], "wall_time_s": record["wall_time_s"],
             "provenance": record["provenance"]}]


def measured_names(record: dict | None) -> set[str]:
    """The candidates whose curves a file holds from complete runs (what a new group need not measure)."""
    if record is None:
        return set()
    return {n for g in groups_of(record) if g["complete"] for n in g["candidates"]}


def check_matches(existing: dict, new: dict, names: list[str], out: Path) -> None:
    """A group joins a curve file only if it is of the same set, measured the same way on the same card
    (curves of two cards are never mixed in one comparison)."""
    diffs = differing(existing, new)
    if set(existing.get("set", existing["curves"])) != set(names):
        diffs.append("the candidate set")
    card = lambda r: (r.get("provenance") or {}).get("device")  # noqa: E731
    if "provenance" in new and card(existing) != card(new):  # a run not built yet has no card to compare
        diffs.append(f"device ({card(existing)} vs {card(new)})")
    if diffs:
        raise ValueError(f"{out} holds curves measured differently ({', '.join(diffs)}): a group of this run "
                         f"cannot join them. Pass another --out, or the file's own settings.")


def merge_group(existing: dict | None, group: dict, names: list[str]) -> dict:
    """The curve file with one run's record (``group``) in it, replacing any earlier run of the same
    candidates (an incomplete one, or one a resume continued); ``names``: every candidate of the set."""
    mine = set(group["curves"])
    old = [] if existing is None else [g for g in groups_of(existing) if not mine & set(g["candidates"])]
    kept = {n for g in old for n in g["candidates"]}
    curves = {n: c for n, c in (existing or {}).get("curves", {}).items() if n in kept} | group["curves"]
    entry = {"candidates": list(group["curves"])} | {k: group[k] for k in
                                                     ("complete", "iterations_done", "wall_time_s", "provenance")}
    groups = old + [entry]
    return group | {
        "curves": curves,
        "set": names,
        "groups": groups,
        "complete": all(g["complete"] for g in groups) and set(names) <= set(curves),
        "iterations_done": min(g["iterations_done"] for g in groups),
        "wall_time_s": round(sum(g["wall_time_s"] for g in groups), 1),
        "provenance": groups[0]["provenance"],  # the first run's; each group keeps its own
    }


def _read(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def settings(oc: OrsoConfig) -> dict:
    """The ``MATCHING`` fields of a measurement run's (task-resolved) config, as its result records them."""
    per_arm = oc.num_envs // oc.num_blocks
    return json_safe({"task": get_task(oc.task).name, "seed": oc.seed, "n_iters": oc.n_iters, "num_envs": per_arm,
                      "env_steps_per_iter": per_arm * oc.ppo.num_steps_per_env, "ppo": oc.ppo.to_dict(),
                      "learner_precision": oc.learner_precision})


def requested(cfg: CurvesConfig, names: list[str]) -> dict:
    """The ``MATCHING`` fields a new run of ``cfg`` would record (before it is built: no card)."""
    return settings(orso_config(cfg, Path("."), len(names), "unused").for_task(get_task(cfg.task)))


def check_same_run(rd: RunDir, asked: dict) -> None:
    """An interrupted run is continued only with the settings it was started with (a resume would keep its
    own and ignore the new ones)."""
    saved = settings(OrsoConfig.from_dict(json.loads(rd.config.read_text()), rd.config))
    diffs = differing(saved, asked)
    if diffs:
        raise ValueError(f"{rd.path} holds this measurement's interrupted run, started with other settings "
                         f"({', '.join(diffs)}): repeat its own settings to continue it, or pass another --run-dir")


def measure_curves(cfg: CurvesConfig, resume: str | None = None) -> dict:
    """Measure (or continue measuring) a curve set, or with ``group_size`` its next group; writes the
    result JSON (the set's file, this run's curves merged into it) and returns its content."""
    from orso_warp.orso import Orso

    if resume:
        run = Orso.resume(resume, stop_after_s=cfg.stop_after_s, progress=cfg.progress)
        meta = json.loads((run.rd.path / "curves.json").read_text())
        out = Path(meta["out"])
        names = meta.get("set") or [a.name for a in run.arms.stats]
    else:
        out = Path(cfg.out) if cfg.out else default_out(cfg)
        names = set_names(cfg)
        existing = _read(out)
        asked = requested(cfg, names)
        if existing is not None and cfg.group_size:  # settings refused before anything is built; the card below
            check_matches(existing, asked, names, out)
        same = existing is not None and not differing(existing, asked)
        todo = [n for n in names if not same or n not in measured_names(existing)]
        if not todo:
            log.info("every candidate of the set is measured already: %s", out)
            return existing  # type: ignore[return-value]
        group = todo[: cfg.group_size] if cfg.group_size else names
        rd = RunDir(cfg.run_dir or default_run_dir(cfg, group if cfg.group_size else None))
        if rd.exists():  # before the set is written into it
            if unfinished_run_of(rd, out, group):
                check_same_run(rd, asked)
                log.info("continuing this measurement's interrupted run: %s", rd.path)
                return measure_curves(cfg, resume=str(rd.path))
            raise FileExistsError(f"{rd.path} already holds a run of another measurement (other candidates or "
                                  "another result file): pass another --run-dir, or --resume that run")
        folder = curve_set_folder(cfg, rd.create(), group)
        atomic_write_json(rd.path / "curves.json", {"out": str(out.resolve()), "set": names, "group": group})
        run = Orso(orso_config(cfg, folder, len(candidate_files(folder)), str(rd.path)), rd)
        if existing is not None and cfg.group_size:
            try:
                check_matches(existing, json_safe(result(run)), names, out)
            except ValueError:
                run.close()
                shutil.rmtree(rd.path)  # nothing trained yet: the folder would only block the next try
                raise
    try:
        run.run()
        record = json_safe(result(run))  # as the file holds it (lists, null for NaN)
    finally:
        run.close()
    # a group (or a resumed run) joins the file; a whole set's run replaces whatever the file held
    merged = merge_group(_read(out) if (cfg.group_size or resume) else None, record, names)
    atomic_write_json(out, merged)
    log.info("curves of %d of %d candidates, %d/%s iterations: %s", len(merged["curves"]), len(names),
             merged["iterations_done"], merged["n_iters"], out)
    return merged


__all__ = ["HUMAN", "SPARSE", "CurvesConfig", "default_run_dir", "measure_curves", "merge_group", "result", "set_names"]
