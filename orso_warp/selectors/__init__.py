"""Reward-selection bandits: which arm (reward candidate) gets the next slice of compute.

The ORSO loop drives them as::

    sel = make_selector("d3rb", K, seed, metric_range=task.metric_range)   # metric_range may be None
    arm = sel.select()                          # single mode: one arm per selection step
    ...train `arm` for one step, measure wacs...
    sel.update(arm, wacs)

or, in split mode (one step's env slots cut into blocks, one block at a time)::

    pending = np.zeros(K, dtype=int)
    for _ in range(num_blocks):
        pending[sel.select(pending)] += 1
    ...train each arm with pending[k] > 0 on pending[k] blocks...
    for k in np.flatnonzero(pending):
        sel.update(k, wacs[k], pulls=int(pending[k]))

and reads the result with ``sel.best_arm(rule)`` / ``sel.best_arms()`` ("mean": highest running
mean; "paper": highest single-step utility). Conventions (pulls, NaN and -inf utilities, the metric
unit the constants are measured in) are in :mod:`orso_warp.selectors.base`; docs/selection.md says
how the defaults were chosen.

Modules: ``base`` (the contract), ``balancing`` (D3RB, ED2RB), ``classic`` (EXP3, UCB, ETC,
epsilon-greedy, round robin, naive).
"""

from __future__ import annotations

from typing import Any

from orso_warp.selectors.balancing import D3RB, ED2RB, BalancingConfig
from orso_warp.selectors.base import OPTIMISTIC_INIT, RULES, SCALES, Selector, weighted_step_utility
from orso_warp.selectors.classic import ETC, EXP3, UCB, EpsilonGreedy, Naive, RoundRobin

SELECTORS: dict[str, type[Selector]] = {
    cls.name: cls for cls in (D3RB, ED2RB, EXP3, UCB, ETC, EpsilonGreedy, RoundRobin, Naive)
}
"""Registry of selector names accepted by :func:`make_selector`."""


def make_selector(name: str, num_arms: int, seed: int = 0, metric_range: tuple[float, float] | None = None,
                  **constants: Any) -> Selector:
    """Build a selector by name ("d3rb", "ed2rb", "exp3", "ucb", "etc", "eps_greedy", "round_robin", "naive").

    ``metric_range``: the (lo, hi) the task declares for its metric, or None (the observed range is
    used); ``constants``: fields of the selector's ``Config``.
    """
    try:
        cls = SELECTORS[name]
    except KeyError:
        raise ValueError(f"unknown selector {name!r}; valid names: {sorted(SELECTORS)}") from None
    return cls(num_arms, seed, metric_range, **constants)


__all__ = [
    "D3RB", "ED2RB", "ETC", "EXP3", "OPTIMISTIC_INIT", "RULES", "SCALES", "SELECTORS", "UCB", "BalancingConfig",
    "EpsilonGreedy", "Naive", "RoundRobin", "Selector", "make_selector", "weighted_step_utility",
]
