"""Regret balancing (Dann, Gentile, Pacchiano 2023): D3RB, ORSO's default selector, and ED2RB.

Both keep a regret coefficient d_i and a potential phi_i per arm and play argmin phi. The rules are
the authors' (orso.md); the one change is the unit of the constants: ``c`` and ``d_min`` multiply
the metric unit s of :meth:`Selector.metric_scale` (the metric's range unless ``scale="absolute"``),
so the misspecification test compares gaps in units of the metric's range and d_i is a pure number.
With ``scale="absolute"`` s = 1 and the rules are exactly the paper's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from orso_warp.selectors.base import Selector, check_scale


@dataclass
class BalancingConfig:
    """Constants of D3RB / ED2RB. Defaults chosen by ``experiments/selector_sweep.py`` (docs/selection.md)."""

    c: float = 0.3
    """Exploration constant multiplying the confidence width, in metric units s (paper: c > 0, s = 1)."""
    delta: float = 0.1
    """Failure probability inside the confidence width (paper value)."""
    d_min: float = 1.0
    """Initial / smallest regret coefficient d_i, in metric units s (paper: 1 with s = 1)."""
    scale: str = "relative"
    """"relative": s = the metric's range (declared, else observed); "absolute": s = 1 (the paper's)."""

    def validate(self) -> None:
        """Reject constants outside the algorithm's domain."""
        if not self.c > 0:
            raise ValueError(f"c must be > 0, got {self.c}")
        if not 0 < self.delta < 1:
            raise ValueError(f"delta must be in (0, 1), got {self.delta}")
        if not self.d_min > 0:
            raise ValueError(f"d_min must be > 0, got {self.d_min}")
        check_scale(self.scale)


class _Balancing(Selector):
    """Shared machinery of D3RB and ED2RB: per-arm d_i and potential phi_i, play argmin phi."""

    Config = BalancingConfig

    def __init__(self, num_arms: int, seed: int = 0, metric_range: tuple[float, float] | None = None,
                 **constants: Any) -> None:
        """See :class:`Selector`; constants are :class:`BalancingConfig` fields."""
        super().__init__(num_arms, seed, metric_range, **constants)
        self._d = np.full(self.num_arms, float(self.cfg.d_min))
        self._phi = np.zeros(self.num_arms)

    def _widths(self) -> np.ndarray | None:
        """b_j = sqrt(ln(K ln n_j / delta) / n_j) for live arms (n_j = count), None while any n_j < 2.

        ln(ln 1) is undefined (the authors' code gets NaN and so never doubles there); we make the
        "no misspecification test until every live arm has two valued pulls" rule explicit.
        """
        n = self._count[self._alive].astype(np.float64)
        if (n < 2).any():
            return None
        b = np.full(self.num_arms, np.nan)
        delta = self.cfg.delta
        b[self._alive] = np.sqrt(np.log(self.num_arms * np.log(n) / delta) / n)
        return b

    def _gap_terms(self) -> tuple[np.ndarray, float] | None:
        """(c s b, s) for the misspecification test, None while it is skipped (a count < 2)."""
        b = self._widths()
        if b is None:
            return None
        _, s = self.metric_scale()
        return self.cfg.c * s * b, s

    def _select(self, pending: np.ndarray) -> int:
        """Round robin (random order) until every live arm was played, then argmin tentative phi."""
        untried = self._untried(pending)
        if untried.any():
            return self._pick(untried)
        # A pending block is a tentative pull: phi grows as sqrt(n) with d held fixed, so a split
        # step's blocks go where the balancing rule would send consecutive single steps.
        n = self._pulls.astype(np.float64)
        phi = self._phi * np.sqrt((n + pending) / np.maximum(n, 1.0))
        return self._argmin_random(phi, self._alive)

    def _extra_state(self) -> dict:
        """d, phi and the current confidence widths b (None while any count < 2)."""
        b = self._widths()
        return {"d": self._d.tolist(), "phi": self._phi.tolist(), "b": None if b is None else b.tolist()}

    def _extra_state_dict(self) -> dict:
        """d and phi."""
        return {"d": self._d.tolist(), "phi": self._phi.tolist()}

    def _load_extra(self, extra: dict) -> None:
        """Restore d and phi."""
        self._d = np.asarray(extra["d"], dtype=np.float64)
        self._phi = np.asarray(extra["phi"], dtype=np.float64)


class D3RB(_Balancing):
    """Data-driven regret balancing, ORSO's default selector.

    After playing arm i: if mean_i + d_i s sqrt(n_i)/n_i + c s b_i < max_j (mean_j - c s b_j) then
    d_i is doubled (arm i under-performs its claimed regret bound); phi_i = d_i sqrt(n_i). Next arm:
    round robin until every arm was played once, then argmin_j phi_j with random tie-break. The test
    is skipped while any live arm has fewer than two valued pulls (see ``_widths``).
    """

    name = "d3rb"

    def _after_update(self, arm: int, utility: float, pulls: int) -> None:
        """Misspecification test (may double d_i), then phi_i = d_i sqrt(pulls_i)."""
        terms = self._gap_terms()
        if terms is not None:
            cb, s = terms
            n = float(self._count[arm])
            lhs = self._mean[arm] + self._d[arm] * s * math.sqrt(n) / n + cb[arm]
            rhs = float(np.max((self._mean - cb)[self._alive]))
            if lhs < rhs:
                self._d[arm] *= 2.0
        self._phi[arm] = self._d[arm] * math.sqrt(self._pulls[arm])


@dataclass
class ED2RBConfig(BalancingConfig):
    """Constants of ED2RB: those of D3RB with its own swept default of ``c``."""

    c: float = 0.03
    """Exploration constant multiplying the confidence width, in metric units s."""


class ED2RB(_Balancing):
    """Estimating data-driven regret balancing: d_i estimated from the gap instead of doubled.

    After playing arm i: d_i = max(d_min, sqrt(n_i) (max_j(mean_j - c s b_j) - (mean_i + c s b_i)) / s),
    phi_i = clip(d_i sqrt(n_i), phi_i, 2 phi_i) (monotone, at most doubling per update; the first
    pull sets phi_i unclipped since there is no previous value). d_i = d_min while any count < 2.
    """

    name = "ed2rb"
    Config = ED2RBConfig

    def _after_update(self, arm: int, utility: float, pulls: int) -> None:
        """Estimate d_i from the gap to the best lower bound, then move phi_i within [phi, 2 phi]."""
        terms = self._gap_terms()
        d = self.cfg.d_min
        if terms is not None:
            cb, s = terms
            first = float(np.max((self._mean - cb)[self._alive]))
            second = self._mean[arm] + cb[arm]
            d = max(d, math.sqrt(self._count[arm]) * (first - second) / s)
        self._d[arm] = d
        target = d * math.sqrt(self._pulls[arm])
        old = self._phi[arm]
        self._phi[arm] = target if old == 0.0 else min(max(target, old), 2.0 * old)
