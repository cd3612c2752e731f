"""What a run shows while it runs and when it ends: history, TensorBoard, timeline, plot and summary.

``history.jsonl`` gets one row per selection step (appended and fsynced, so a kill loses at most the
step in progress); TensorBoard one scalar per arm and iteration (task metric, losses, reward
components); ``timeline.mcap`` the selection for Foxglove, rewritten after every step; ``plot.png`` and
``summary.json`` at the end.
"""

from __future__ import annotations

import contextlib
import json
import logging
from pathlib import Path

from orso_warp import distributed
from orso_warp.run_dir import RunDir, atomic_write_json, json_safe


class RunLogger:
    """The run folder's logs; ``history`` is the list of rows written so far."""

    def __init__(self, rd: RunDir, task_name: str, selector: str, write: bool = True):
        self.rd = rd
        self.task_name = task_name
        self.selector = selector
        self.write = write
        """False: keep ``history`` in memory, write nothing (the ranks but rank 0 of a torchrun run)."""
        self.history: list[dict] = []
        self._tb = None

    def iteration(self, arm: int, name: str, env_steps: int, cs: float, losses: dict, comps: dict) -> None:
        """TensorBoard scalars of one arm after one PPO iteration, at the run's env-step count."""
        if not self.write:
            return
        if self._tb is None:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(str(self.rd.tb))
        tag = f"arm{arm}_{name}"
        self._tb.add_scalar(f"task_metric/{tag}", cs, env_steps)
        for key, v in losses.items():
            self._tb.add_scalar(f"loss/{tag}/{key}", v, env_steps)
        for key, v in comps.items():
            self._tb.add_scalar(f"reward/{tag}/{key}", v, env_steps)

    def step(self, row: dict) -> None:
        """A finished selection step: its history row, and the timeline redrawn."""
        self.history.append(row)
        if self.write:
            self.rd.append_history(row)
            self._write_timeline()

    def resume(self, num_steps: int) -> None:
        """Keep the rows of the first ``num_steps`` steps (those the checkpoint covers); rank 0's rows on
        every rank of a torchrun run."""
        self.history = distributed.from_rank0(lambda: self.rd.truncate_history(num_steps))

    def _write_timeline(self) -> None:
        from orso_warp.mcap_log import write_timeline

        records = [
            {k: r[k] for k in ("step", "env_steps", "allocation", "slots", "utility", "selector")}
            | {"round": r.get("round", 0)}
            | {"estimates": r["selector"].get("mean"), "pulls": r["selector"].get("pulls")}
            for r in self.history
        ]
        write_timeline(self.rd.timeline, json_safe(records), metadata={"task": self.task_name, "selector": self.selector})

    def finish(self, summary: dict, arms: list) -> None:
        """summary.json and plot.png."""
        if not self.write:
            return
        atomic_write_json(self.rd.summary, json_safe(summary))
        from orso_warp.plots import plot_run

        plot_run(self.rd, arms, self.history)
        self.close()

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def human_normalised(score: float, human_run: str | None, sparse_run: str | None) -> dict:
    """(score - sparse) / |human - sparse| from the summaries of the two baseline runs."""
    if not human_run or not sparse_run:
        return {}
    human = json.loads((Path(human_run) / "summary.json").read_text())["task_score"]
    sparse = json.loads((Path(sparse_run) / "summary.json").read_text())["task_score"]
    if human is None or sparse is None or human == sparse:
        return {"human_score": human, "sparse_score": sparse, "human_normalised_score": None}
    return {
        "human_score": human,
        "sparse_score": sparse,
        "human_normalised_score": (score - sparse) / abs(human - sparse),
    }


def attach_run_log(rd: RunDir) -> logging.Handler:
    """Everything the package logs, tracebacks included, also goes to RUN_DIR/run.log."""
    handler = logging.FileHandler(rd.log)
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    logger = logging.getLogger("orso_warp")
    logger.addHandler(handler)
    if logger.getEffectiveLevel() > logging.INFO:
        logger.setLevel(logging.INFO)
    return handler


@contextlib.contextmanager
def logged_failure(run):
    """An exception inside the loop goes to RUN_DIR/run.log with its traceback, then on to the caller."""
    try:
        yield
    except BaseException as e:
        if not isinstance(e, (KeyboardInterrupt, SystemExit)):
            logging.getLogger("orso_warp.orso").exception(
                "training failed in selection step %d (%s)", run.saved_steps, run.rd.resume_hint(run.saved_steps))
        raise


__all__ = ["RunLogger", "attach_run_log", "human_normalised", "logged_failure"]
