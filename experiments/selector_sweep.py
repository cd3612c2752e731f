"""Selectors on synthetic learning-curve problems: do the defaults work on every metric scale?

Each arm is a learner whose noise-free task metric after x selection steps of training is
a_k (1 - exp(-x / tau_k)); the selector sees one step utility per played arm and step,
``offset + mult * (value + noise)``, exactly as the ORSO loop feeds it (split mode: blocks handed
out one at a time with ``pending``, one update per arm with ``pulls``; NaN utilities for steps in
which no episode ended; -inf when a reward crashes, which retires the arm). Arm 0 of every problem
has the highest asymptote; arms are shuffled per seed. Noise streams are shared across selectors
(common random numbers), so differences between rows are not sampling noise of the problems.

Reported per run: ``share`` = fraction of pulls given to the best arm; ``final`` = noise-free value
of the best live arm at the end (the pick of a final deterministic evaluation of every live arm),
as a fraction of the best asymptote; ``top`` = the best arm got more pulls than any other arm;
``anytime`` = the same value averaged over the ends of the 5 full trainings of the budget (how soon
a good policy exists).

    python experiments/selector_sweep.py --jobs 2   # 16 seeds, the tables of docs/selection.md
    python experiments/selector_sweep.py --quick    # 3 seeds, a smaller grid (a smoke test)

Pure numpy through ``orso_warp.selectors``; prints markdown tables.
"""

from __future__ import annotations

import argparse
import itertools
import math
import multiprocessing
import time
from dataclasses import dataclass, field

import numpy as np

from orso_warp.selectors import SELECTORS, make_selector


@dataclass(frozen=True)
class Problem:
    """K synthetic learners; arm 0 has the highest asymptote."""

    name: str
    a: tuple[float, ...]
    """Asymptote of each arm's learning curve (normalised units, best = 1)."""
    tau: tuple[float, ...]
    """Time constant of each curve, in selection steps of training."""
    sigma: float = 0.05
    """Noise std of a single-step utility (normalised units; split mode: times sqrt(blocks / pulls))."""
    nan_prob: float = 0.0
    """Probability that a step's utility is NaN (no episode ended)."""
    nan_first: dict[int, int] = field(default_factory=dict)
    """arm -> its first n updates are NaN (a slow learner whose episodes all run long at first)."""
    crash_at: dict[int, int] = field(default_factory=dict)
    """arm -> its j-th update (1-based) is -inf (the reward code crashed)."""


PROBLEMS = [
    Problem("slow_best", (1.0, 0.8, 0.75, 0.7, 0.6, 0.5, 0.4, 0.3), (40, 5, 8, 10, 15, 20, 25, 30)),
    Problem("fast_best", (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3), (10, 20, 25, 30, 30, 30, 30, 30)),
    Problem("same_speed", (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3), (30,) * 8),
    Problem("fast_plateaus", (1.0, 0.75, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2), (25, 2, 3, 5, 5, 5, 5, 5)),
    Problem("noisy", (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3), (20, 15, 20, 25, 20, 15, 20, 25), sigma=0.25),
    Problem("crashed", (1.0, 0.95, 0.9, 0.7, 0.6, 0.5, 0.4, 0.3), (25, 5, 10, 20, 20, 20, 20, 20),
            crash_at={1: 15, 2: 1, 3: 40}),
    Problem("nan_steps", (1.0, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2), (30, 8, 10, 15, 20, 20, 20, 20),
            nan_prob=0.3, nan_first={0: 3}),
    Problem("separated", (1.0, 0.8, 0.6, 0.4, 0.2), (2,) * 5),
    Problem("k16", tuple(np.linspace(1.0, 0.4, 16).round(2)), (25, 5, 30, 10, 40, 15, 20, 35, 5, 10, 25, 30, 8, 12, 18, 22)),
]
"""One full training is 100 selection steps (n_iters // 100 iterations each), the budget 5 of them."""

SCALES = [("x1", 1.0, 0.0), ("x500", 500.0, 0.0), ("x0.01", 0.01, 0.0), ("-1+0.2x", 0.2, -1.0)]
"""(label, mult, offset): the utility the selector sees is offset + mult * normalised value."""

STEPS = 500
"""Selection steps per run: B = 5 full trainings of 100 steps each, the paper's smallest budget."""
BLOCKS = 4
"""Blocks per step in split mode."""
CHECK_EVERY = 100
"""``anytime`` averages the best live arm's value after every CHECK_EVERY steps (each full training)."""


@dataclass(frozen=True)
class Config:
    """A selector with constants; ``declared``: pass the problem's true range as metric_range."""

    label: str
    name: str
    constants: tuple[tuple[str, float | str], ...] = ()
    declared: bool = False


PAPER = (("scale", "absolute"), ("c", 1.0), ("d_min", 1.0))
MAIN = [
    Config("d3rb (default)", "d3rb"),
    Config("d3rb, declared range", "d3rb", declared=True),
    Config("d3rb absolute c=1 d_min=1 (paper)", "d3rb", PAPER),
    Config("ed2rb (default)", "ed2rb"),
    Config("ed2rb absolute c=1 d_min=1", "ed2rb", PAPER),
    Config("ucb (default)", "ucb"),
    Config("ucb absolute alpha=1", "ucb", (("scale", "absolute"),)),
    Config("exp3 (default)", "exp3"),
    Config("etc", "etc"),
    Config("eps_greedy", "eps_greedy"),
    Config("round_robin", "round_robin"),
]


def run(cfg: Config, prob: Problem, mult: float, offset: float, seed: int, blocks: int = 1) -> dict[str, float]:
    """One selector on one problem; returns share, final, top and the final values under each best-arm rule."""
    rng = np.random.default_rng([seed, len(prob.name), sum(map(ord, prob.name))])
    k = len(prob.a)
    perm = rng.permutation(k)  # problem arm perm[i] sits at selector index i
    a, tau = np.asarray(prob.a)[perm], np.asarray(prob.tau, dtype=float)[perm]
    best = int(np.flatnonzero(perm == 0)[0])
    nan_first = np.array([prob.nan_first.get(int(p), 0) for p in perm])
    crash_at = np.array([prob.crash_at.get(int(p), 0) for p in perm])
    max_updates = STEPS * blocks
    noise = rng.standard_normal((k, max_updates))
    nan = rng.random((k, max_updates)) < prob.nan_prob
    metric_range = (offset, offset + mult) if cfg.declared else None
    sel = make_selector(cfg.name, k, seed=seed, metric_range=metric_range, **dict(cfg.constants))
    progress = np.zeros(k)
    updates = np.zeros(k, dtype=np.int64)
    dead = np.zeros(k, dtype=bool)
    anytime = []
    for t in range(STEPS):
        pending = np.zeros(k, dtype=np.int64)
        for _ in range(blocks):
            pending[sel.select(pending if blocks > 1 else None)] += 1
        for arm in np.flatnonzero(pending):
            m, j = int(pending[arm]), int(updates[arm])
            progress[arm] += m / blocks
            updates[arm] += 1
            if crash_at[arm] and j + 1 >= crash_at[arm]:
                u, dead[arm] = -math.inf, True
            elif j < nan_first[arm] or nan[arm, j]:
                u = math.nan
            else:
                v = a[arm] * (1 - math.exp(-progress[arm] / tau[arm]))
                u = offset + mult * (v + prob.sigma * math.sqrt(blocks / m) * noise[arm, j])
            sel.update(int(arm), u, pulls=m)
        if (t + 1) % CHECK_EVERY == 0:
            anytime.append(max(float(np.where(dead, 0.0, a * (1 - np.exp(-progress / tau))).max()), 0.0))
        if dead.all():
            break
    st = sel.state()
    pulls = np.asarray(st["pulls"], dtype=float)
    alive = ~np.asarray(st["retired"])
    value = np.where(alive, a * (1 - np.exp(-progress / tau)), -np.inf) / a.max()
    pick = {rule: sel.best_arm(rule) for rule in ("mean", "paper")}
    others = np.delete(pulls, best)
    return {
        "share": pulls[best] / pulls.sum(),
        "final": float(max(value.max(), 0.0)),
        "anytime": float(np.sum(anytime) / (STEPS // CHECK_EVERY) / a.max()),
        "top": float(pulls[best] > others.max()),
        **{f"final_{r}": float(value[p]) if p is not None and alive[p] else 0.0 for r, p in pick.items()},
    }


def sweep(cfg: Config, probs: list[Problem], mult: float, offset: float, seeds: int, blocks: int = 1) -> dict:
    """{problem name: {metric: (seeds,) array}} for one selector config on one scale."""
    out = {}
    for prob in probs:
        rows = [run(cfg, prob, mult, offset, s, blocks) for s in range(seeds)]
        out[prob.name] = {key: np.array([r[key] for r in rows]) for key in rows[0]}
    return out


def avg(res: dict, key: str) -> float:
    """Mean over problems of the per-problem mean of ``key``."""
    return float(np.mean([v[key].mean() for v in res.values()]))


def worst(res: dict, key: str) -> float:
    """Smallest per-problem mean of ``key``."""
    return float(min(v[key].mean() for v in res.values()))


def fmt(x: float) -> str:
    return f"{x:.2f}"


def table_scales(results: dict, seeds: int) -> str:
    """Per scale: mean best-arm share / mean final over problems; worst problem's share; top rate."""
    head = ("| selector | " + " | ".join(f"{lab}: share / final" for lab, _, _ in SCALES)
            + " | worst share | top | anytime |")
    lines = [head, "|" + "---|" * (len(SCALES) + 4)]
    for cfg in MAIN:
        cells = [f"{fmt(avg(results[cfg.label, lab], 'share'))} / {fmt(avg(results[cfg.label, lab], 'final'))}"
                 for lab, _, _ in SCALES]
        ws = min(worst(results[cfg.label, lab], "share") for lab, _, _ in SCALES)
        top = min(avg(results[cfg.label, lab], "top") for lab, _, _ in SCALES)
        anytime = avg(results[cfg.label, "x1"], "anytime")
        lines.append(f"| {cfg.label} | " + " | ".join(cells) + f" | {fmt(ws)} | {fmt(top)} | {fmt(anytime)} |")
    return "\n".join(lines)


def table_problems(results: dict, probs: list[Problem], label: str) -> str:
    """Per problem at one scale: share (final) of every main config."""
    lines = ["| selector | " + " | ".join(p.name for p in probs) + " |", "|" + "---|" * (len(probs) + 1)]
    for cfg in MAIN:
        res = results[cfg.label, label]
        cells = [f"{fmt(res[p.name]['share'].mean())} ({fmt(res[p.name]['final'].mean())})" for p in probs]
        lines.append(f"| {cfg.label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def consts_label(consts: tuple) -> str:
    return " ".join(f"{k}={v}" for k, v in consts)


TIE = 0.003
"""Mean final values this close count as equal when choosing constants (about one standard error)."""


def choose(grid: dict) -> tuple:
    """The rule that picked the defaults: the highest mean final value (the policy the run ends
    with); among constants within TIE of it, the largest mean best-arm share (the least compute
    spent elsewhere)."""
    top = max(avg(res, "final") for res in grid.values())
    return max((c for c, res in grid.items() if avg(res, "final") >= top - TIE), key=lambda c: avg(grid[c], "share"))


def table_grid(name: str, grid: dict, default: tuple, chosen: tuple) -> str:
    """Constants grid of one selector (scale x1): mean share, worst share, mean final, worst final."""
    lines = [f"| {name} constants | mean share | worst share | mean final | worst final | top | anytime |",
             "|---|---|---|---|---|---|---|"]
    for consts, res in grid.items():
        mark = (" **default**" if consts == default else "") + (" (chosen)" if consts == chosen else "")
        lines.append(f"| {consts_label(consts)}{mark} | {fmt(avg(res, 'share'))} | "
                     f"{fmt(worst(res, 'share'))} | {avg(res, 'final'):.3f} | {fmt(worst(res, 'final'))} | "
                     f"{fmt(avg(res, 'top'))} | {avg(res, 'anytime'):.3f} |")
    return "\n".join(lines)


def table_hindsight(grid: dict, default: tuple, probs: list[Problem], seeds: int) -> str:
    """Per problem: the default's final vs the best grid point's in hindsight, with standard errors."""
    lines = ["| problem | default share | default final | best-in-hindsight constants | its final | gap / SE |",
             "|---|---|---|---|---|---|"]
    d = grid[default]
    for p in probs:
        best = max(grid, key=lambda c: grid[c][p.name]["final"].mean())
        diff = grid[best][p.name]["final"] - d[p.name]["final"]
        se = diff.std(ddof=1) / math.sqrt(seeds) if seeds > 1 else math.nan
        ratio = diff.mean() / se if se > 0 else 0.0
        lines.append(f"| {p.name} | {fmt(d[p.name]['share'].mean())} | {d[p.name]['final'].mean():.3f} | "
                     f"{consts_label(best)} | {grid[best][p.name]['final'].mean():.3f} | "
                     f"{ratio:.1f} |")
    return "\n".join(lines)


def table_rules(results: dict) -> str:
    """Final value of the arm each best-arm rule picks (scale x1), averaged over problems."""
    lines = ["| selector | final evaluation | paper (max step utility) | running mean |", "|---|---|---|---|"]
    for cfg in MAIN:
        res = results[cfg.label, "x1"]
        lines.append(f"| {cfg.label} | {fmt(avg(res, 'final'))} | {fmt(avg(res, 'final_paper'))} | "
                     f"{fmt(avg(res, 'final_mean'))} |")
    return "\n".join(lines)


def table_split(split: dict) -> str:
    lines = [f"| selector (split, {BLOCKS} blocks) | mean share | worst share | mean final | top |", "|---|---|---|---|---|"]
    for label, res in split.items():
        lines.append(f"| {label} | {fmt(avg(res, 'share'))} | {fmt(worst(res, 'share'))} | "
                     f"{fmt(avg(res, 'final'))} | {fmt(avg(res, 'top'))} |")
    return "\n".join(lines)


GRIDS = {
    "d3rb": [(("c", c), ("d_min", d)) for c, d in itertools.product((0.03, 0.1, 0.3, 1.0), (0.3, 1.0, 3.0))],
    "ed2rb": [(("c", c), ("d_min", d)) for c, d in itertools.product((0.03, 0.1, 0.3, 1.0), (0.3, 1.0, 3.0))],
    "ucb": [(("alpha", a),) for a in (0.5, 1.0, 1.5, 2.0)],
    "exp3": [(("eta", e),) for e in (0.05, 0.1, 0.2)],
}
"""Relative constants tried per family (scale x1; by affine invariance the same on every scale)."""
QUICK_GRIDS = {
    "d3rb": [(("c", c), ("d_min", 1.0)) for c in (0.1, 0.3, 1.0)],
    "ed2rb": [(("c", c), ("d_min", 1.0)) for c in (0.03, 0.1)],
    "ucb": [(("alpha", a),) for a in (1.0, 1.5)],
    "exp3": [(("eta", 0.1),)],
}


def default_of(name: str, consts: tuple) -> tuple:
    """The family's current default values of the constants named in ``consts``."""
    cfg = SELECTORS[name].Config()
    return tuple((k, getattr(cfg, k)) for k, _ in consts)


def _sweep_job(job: tuple) -> dict:
    """Pool worker: one (config, mult, offset, seeds, blocks) sweep over every problem."""
    cfg, mult, offset, seeds, blocks = job
    return sweep(cfg, PROBLEMS, mult, offset, seeds, blocks)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 seeds and a small grid (about a minute)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per problem (default 16, --quick 3)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    args = ap.parse_args()
    seeds = args.seeds or (3 if args.quick else 16)
    probs = PROBLEMS
    t0 = time.perf_counter()

    jobs: dict[tuple, tuple] = {}
    for cfg in MAIN:
        for lab, mult, off in SCALES:
            jobs["main", cfg.label, lab] = (cfg, mult, off, seeds, 1)
        if "absolute" not in cfg.label and "declared" not in cfg.label:
            jobs["split", cfg.label] = (cfg, 1.0, 0.0, seeds, BLOCKS)
    for name, cands in (QUICK_GRIDS if args.quick else GRIDS).items():
        for c in cands:
            jobs["grid", name, c] = (Config("", name, c), 1.0, 0.0, seeds, 1)
    if args.jobs > 1:
        with multiprocessing.Pool(args.jobs) as pool:
            done = dict(zip(jobs, pool.map(_sweep_job, jobs.values(), chunksize=1)))
    else:
        done = {key: _sweep_job(job) for key, job in jobs.items()}
    results = {key[1:]: v for key, v in done.items() if key[0] == "main"}
    split = {key[1]: v for key, v in done.items() if key[0] == "split"}
    grids: dict[str, dict] = {}
    for key, v in done.items():
        if key[0] == "grid":
            grids.setdefault(key[1], {})[key[2]] = v

    print(f"# Selector sweep ({seeds} seeds, {STEPS} steps, {len(probs)} problems, "
          f"{time.perf_counter() - t0:.0f} s with {args.jobs} job(s))\n")
    print("## Every scale (mean over problems; share = best arm's pulls, final = best live arm's value)\n")
    print(table_scales(results, seeds), "\n")
    print("## Per problem, scale x1: share (final)\n")
    print(table_problems(results, probs, "x1"), "\n")
    print("## Per problem, scale x500: share (final)\n")
    print(table_problems(results, probs, "x500"), "\n")
    for name, grid in grids.items():
        default, chosen = default_of(name, next(iter(grid))), choose(grid)
        print(f"## {name} constants (relative), scale x1\n")
        print(table_grid(name, grid, default, chosen), "\n")
        if chosen != default:
            print(f"note: the rule chooses {consts_label(chosen)}, the default is {consts_label(default)}\n")
    d3rb = grids["d3rb"]
    d3rb_default = default_of("d3rb", next(iter(d3rb)))
    if d3rb_default in d3rb:
        print("## d3rb default vs the best constants in hindsight, per problem\n")
        print(table_hindsight(d3rb, d3rb_default, probs, seeds), "\n")
    print("## Which arm is called best: the value of each rule's pick (scale x1)\n")
    print(table_rules(results), "\n")
    print("## Split mode (defaults, scale x1)\n")
    print(table_split(split))


if __name__ == "__main__":
    main()
