"""The end of a run: its summary (``summary.json``) and the best candidate's recorded episodes.

The best candidate is the rounds' overall best by the run's best-arm rule (``evaluation.py``: the final
evaluation by default); a run whose every arm was quarantined says so and names none.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from orso_warp import distributed
from orso_warp.run_logger import human_normalised

if TYPE_CHECKING:
    from orso_warp.orso import Orso

log = logging.getLogger("orso_warp.orso")


def finish_run(run: Orso) -> dict:
    """The run's summary; on rank 0 also written (summary.json, plot) and the best arm's episodes recorded."""
    best = run.rounds.best_overall(run)  # over every round; the current set's own best when rounds == 1
    rules = best.pop("rules", None) if best else None
    if best is None:
        log.error("every arm was quarantined: no reward candidate to report (see summary.json arms)")
        best = dict.fromkeys(("arm", "name", "round", "estimate", "checkpoint", "last_utility", "score_max"))
    elif best["round"] == run.round and distributed.is_rank0():
        run.rounds.save_best(run, best)
    summary = {
        "task": run.task.name,
        "metric": run.task.metric_doc,
        "selector": run.cfg.selector,
        "mode": run.cfg.mode,
        "baseline": run.cfg.baseline,
        "best_arm": best["arm"],
        "best_candidate": best["name"],
        "best_round": best["round"],
        "best_rule": run.best_rule,
        "best_estimate": best["estimate"],
        "best_checkpoint": best["checkpoint"],
        "task_score": best["estimate"] if run.best_rule == "eval" else best["last_utility"],
        "task_score_max": best["score_max"],
        "best": rules,
        "round": run.round,
        "generation": run.rounds.events,
        "env_steps": run.total_env_steps,
        "budget_env_steps": run.budget_env_steps,
        "wall_time_s": run.wall_time,
        "selection_steps": run.step_index,
        "arms": [
            {"name": a.name, "pulls": a.pulls, "env_steps": a.env_steps, "last_utility": a.last_utility,
             "quarantined": a.quarantined, "unstable_worlds": a.unstable}
            for a in run.arms.stats
        ],
    }
    if best["name"] is None:
        summary["no_best"] = "every arm was quarantined"
    if not distributed.is_rank0():  # what follows reads or writes files: rank 0's job
        return summary
    summary.update(human_normalised(summary["task_score"], run.cfg.human_run, run.cfg.sparse_run))
    run.log.finish(summary, run.arms.stats)
    if run.cfg.record_episodes > 0 and best["name"] is not None:
        from orso_warp.record import record_arm, record_checkpoint

        if best["round"] == run.round:
            record_arm(run, best["arm"], run.cfg.record_episodes)
        else:  # the overall best is an arm of an earlier round: replay its saved checkpoint
            record_checkpoint(run.rd, best, run.cfg.record_episodes, device=run.cfg.device,
                              seed=run.cfg.seed + 1)
    return summary


__all__ = ["finish_run"]
