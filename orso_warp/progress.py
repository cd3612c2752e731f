"""Live progress of a run: a progress bar over the env-step budget and a per-arm table (rich)."""

from __future__ import annotations

import math
import sys

from rich.console import Console, Group
from rich.live import Live
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table


def _fmt(x) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.3g}"


class RunProgress:
    """Context manager; ``update(row)`` after every selection step. Plain lines when not a terminal."""

    def __init__(self, run, enabled: bool = True):
        self.run = run
        self.enabled = enabled
        self.console = Console(stderr=True)
        self.interactive = self.console.is_terminal
        self.bar = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.completed:,.0f}/{task.total:,.0f} env steps"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=self.console,
        )
        self.job = self.bar.add_task(f"ORSO {run.task.name} {run.cfg.selector}/{run.cfg.mode}",
                                     total=run.budget_env_steps, completed=run.total_env_steps)
        self.live: Live | None = None

    def table(self, row: dict | None) -> Table:
        t = Table(box=None, header_style="bold")
        for col in ("arm", "candidate", "estimate", "last", "pulls", "slots", "env steps", "status"):
            t.add_column(col)
        sel = row["selector"] if row else {}
        arms = self.run.arms.stats
        for k, a in enumerate(arms):
            est = sel.get("mean", [None] * len(arms))[k]
            slots = row["slots"][k] if row else 0
            status = "quarantined" if a.quarantined else ("training" if slots else "")
            t.add_row(str(k), a.name, _fmt(est if est != 1e5 else None), _fmt(a.last_utility), str(a.pulls),
                      str(slots), f"{a.env_steps:,}", status)
        return t

    def __enter__(self) -> RunProgress:
        if self.enabled and self.interactive:
            self.live = Live(Group(self.bar, self.table(None)), console=self.console, refresh_per_second=4)
            self.live.__enter__()
        return self

    def update(self, row: dict) -> None:
        self.bar.update(self.job, completed=self.run.total_env_steps)
        if not self.enabled:
            return
        if self.live is not None:
            self.live.update(Group(self.bar, self.table(row)))
            return
        alloc = ",".join(str(s) for s in row["slots"])
        est = " ".join(_fmt(u) for u in row["utility"])
        print(f"[orso] step {row['step']} env_steps {row['env_steps']:,}/{self.run.budget_env_steps:,} "
              f"slots [{alloc}] utility [{est}] t={row['wall_time']:.0f}s", file=sys.stderr, flush=True)

    def __exit__(self, *exc) -> None:
        if self.live is not None:
            self.live.__exit__(*exc)
