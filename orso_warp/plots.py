"""The run's PNG: task metric per arm vs env steps, and slot allocation over the run."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # files only; no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_run(rd, arms, history: list[dict]) -> None:
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 8), sharex=True)
    for k, a in enumerate(arms):
        if a.curve:
            x, y = zip(*a.curve)
            ax1.plot(x, y, ".-", ms=3, lw=1, label=f"{k}: {a.name}" + (" (quarantined)" if a.quarantined else ""))
    ax1.set_ylabel("task metric (recent episodes)")
    ax1.set_title("ORSO: task metric per arm")
    ax1.legend(fontsize=7, loc="best")
    if history:
        # Step i spans the env steps from the previous row's count to its own (rows count at their end):
        # edges 0, x_0, x_1, ... with step i's shares held over [edge i, edge i+1), so the first step shows too.
        edges = np.array([0] + [r["env_steps"] for r in history])
        slots = np.array([r["slots"] for r in history], dtype=float)
        frac = slots / slots.sum(axis=1, keepdims=True).clip(min=1)
        ax2.stackplot(edges, np.vstack([frac, frac[-1:]]).T, labels=[a.name for a in arms], step="post")
    ax2.set_ylabel("share of env slots")
    ax2.set_xlabel("env steps (all arms)")
    ax2.set_ylim(0, 1)
    fig.tight_layout()
    fig.savefig(rd.plot, dpi=110)
    plt.close(fig)
