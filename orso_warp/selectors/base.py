"""The selector contract: per-arm estimates, pulls, retirement, the metric scale, best arm, resume.

Every selector sees only per-arm utilities (the task-metric estimate of one selection step, "wacs",
see :func:`weighted_step_utility`) and pull counts. Conventions shared by all selectors:

- ``pulls[k]`` counts blocks of compute given to arm k (an update with ``pulls=m`` adds m).
- ``mean[k]`` is the pull-weighted running mean of the finite utilities arm k received. It starts at
  the paper's optimistic 1e5; the first finite utility replaces it (the prior has weight zero).
- ``count[k]`` counts the pulls that carried a finite utility. A NaN utility (no episode ended during
  the step, so the task metric is unknown) spends compute (``pulls``) but leaves ``mean``/``count``
  untouched. Confidence widths use ``count``; balancing potentials and round robin use ``pulls``.
- A utility of -inf (the reward code crashed) retires the arm: it is never selected again.
- Constants that add to a mean (D3RB/ED2RB ``c`` and ``d_min``, UCB ``alpha``; EXP3's gains) are
  measured in the metric's *unit* s, see :meth:`Selector.metric_scale`. With the default
  ``scale="relative"`` s is the span of the task's declared ``metric_range`` if it has one, else the
  range (max - min) of the finite utilities seen so far, so a selector behaves the same on a metric
  and on any affine change of its units (``a u + b``, a > 0). ``scale="absolute"`` makes s = 1: the
  constants are in metric units, as in the paper. docs/selection.md says why and how the defaults
  were chosen.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar

import numpy as np

OPTIMISTIC_INIT = 1e5
"""Initial estimate of every arm (the authors' optimistic start)."""

SCALES = ("relative", "absolute")
"""Values of the ``scale`` constant of the selectors whose constants add to a mean."""

RULES = ("mean", "paper")
"""Best-arm rules: highest running mean of step utilities; highest single-step utility (the paper's)."""


def weighted_step_utility(cs: list[float], gamma: float) -> float:
    """wacs = sum_j cs_j g^(L-1-j) / sum_j g^(L-1-j) over the L iterations of a step, NaN entries skipped.

    Recent iterations weigh more (gamma < 1). Returns NaN if every entry is NaN (or the list is empty).
    """
    if gamma < 0.0:
        raise ValueError(f"gamma must be >= 0, got {gamma}")
    x = np.asarray(cs, dtype=np.float64)
    if x.size == 0:
        return math.nan
    w = float(gamma) ** np.arange(x.size - 1, -1, -1, dtype=np.float64)
    ok = ~np.isnan(x)
    wsum = float(w[ok].sum())
    # gamma = 0 puts all weight on the last entry; if that one is NaN there is nothing to average.
    if wsum <= 0.0:
        return math.nan
    return float((x[ok] * w[ok]).sum() / wsum)


def check_scale(scale: str) -> None:
    """Reject a ``scale`` constant outside :data:`SCALES`."""
    if scale not in SCALES:
        raise ValueError(f"scale must be one of {SCALES}, got {scale!r}")


def check_count(name: str, value: float) -> None:
    """Reject a count constant that is not an integer >= 1."""
    if int(value) != value or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value}")


def _check_range(metric_range: tuple[float, float] | None) -> tuple[float, float] | None:
    """A finite (lo, hi) with lo < hi, or None."""
    if metric_range is None:
        return None
    lo, hi = (float(v) for v in metric_range)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"metric_range must be finite (lo, hi) with lo < hi, got {metric_range}")
    return lo, hi


# --- Base class -----------------------------------------------------------------------------------


@dataclass
class NoConstants:
    """Constants of a selector that has none."""

    def validate(self) -> None:
        """Nothing to check."""


class Selector(ABC):
    """A K-armed bandit over reward candidates; pure numpy, deterministic given its seed.

    Subclasses set ``name`` and ``Config`` (a dataclass of constants with ``validate()``; a ``scale``
    field opts into the metric unit of :meth:`metric_scale`), and implement ``_select``; they may
    hook ``_after_update`` / ``_on_retire`` and extend the state.
    """

    name: ClassVar[str] = "selector"
    Config: ClassVar[type] = NoConstants
    default_rule: ClassVar[str] = "mean"
    """The rule :meth:`best_arm` uses when none is named."""

    num_arms: int
    """K, the number of arms."""
    seed: int
    """Seed of the selector's own numpy Generator (tie-breaks, first arm, sampling)."""
    cfg: Any
    """The constants, an instance of ``Config``."""
    metric_range: tuple[float, float] | None
    """(lo, hi) the task declares its metric to span, or None (then the observed range is used)."""

    def __init__(self, num_arms: int, seed: int = 0, metric_range: tuple[float, float] | None = None,
                 **constants: Any) -> None:
        """Build a fresh selector; ``constants`` are the fields of ``Config`` (unknown names raise)."""
        if int(num_arms) != num_arms or num_arms < 1:
            raise ValueError(f"num_arms must be an integer >= 1, got {num_arms}")
        valid = [f.name for f in fields(self.Config)]
        unknown = sorted(set(constants) - set(valid))
        if unknown:
            raise ValueError(f"{self.name}: unknown constants {unknown}; valid: {valid}")
        self.cfg = self.Config(**constants)
        self.cfg.validate()
        self.metric_range = _check_range(metric_range)
        self.num_arms = int(num_arms)
        self.seed = int(seed)
        self._rng = np.random.default_rng(seed)
        k = self.num_arms
        self._mean = np.full(k, OPTIMISTIC_INIT, dtype=np.float64)
        self._count = np.zeros(k, dtype=np.int64)
        self._pulls = np.zeros(k, dtype=np.int64)
        self._max = np.full(k, -np.inf, dtype=np.float64)
        self._retired = np.zeros(k, dtype=bool)
        self._lo = math.inf  # smallest / largest finite utility seen, any arm
        self._hi = -math.inf

    # --- public API ---

    def select(self, pending: np.ndarray | None = None) -> int:
        """Next arm to play; ``pending[k]`` = blocks already given to arm k in this selection step.

        Count-based rules treat pending blocks as tentative pulls, so a split step's blocks spread the
        way the rule says. Never returns a retired arm; raises RuntimeError if every arm is retired.
        """
        if self._retired.all():
            raise RuntimeError(f"{self.name}: every arm is retired, nothing to select")
        if pending is None:
            p = np.zeros(self.num_arms, dtype=np.int64)
        else:
            p = np.asarray(pending)
            if p.shape != (self.num_arms,) or (p < 0).any():
                raise ValueError(f"pending must be a non-negative array of shape ({self.num_arms},)")
            p = p.astype(np.int64)
        arm = int(self._select(p))
        assert not self._retired[arm], "selector rule returned a retired arm"
        return arm

    def update(self, arm: int, utility: float, pulls: int = 1) -> None:
        """Record the utility of one played arm; its ``pulls`` blocks count as that many pulls.

        -inf retires the arm (its reward crashed); NaN counts the pulls but carries no value.
        """
        self._check_arm(arm)
        if pulls < 1:
            raise ValueError(f"pulls must be >= 1, got {pulls}")
        if self._retired[arm]:
            raise ValueError(f"{self.name}: arm {arm} is retired and cannot be updated")
        u = float(utility)
        if u == math.inf:
            raise ValueError("utility +inf is not a valid task-metric estimate")
        self._pulls[arm] += pulls
        if u == -math.inf:
            self._mean[arm] = -math.inf
            self.retire(arm)
            return
        if not math.isnan(u):
            n = self._count[arm]
            self._mean[arm] = u if n == 0 else (self._mean[arm] * n + u * pulls) / (n + pulls)
            self._count[arm] = n + pulls
            self._max[arm] = max(self._max[arm], u)
            self._lo, self._hi = min(self._lo, u), max(self._hi, u)
        self._after_update(arm, u, pulls)

    def retire(self, arm: int) -> None:
        """Quarantine an arm: it is never selected again and is excluded from ``best_arm``."""
        self._check_arm(arm)
        if not self._retired[arm]:
            self._retired[arm] = True
            self._on_retire(arm)

    def metric_scale(self) -> tuple[float, float]:
        """(origin, unit s > 0) in which the constants are measured.

        ``scale="absolute"`` (or a selector without a ``scale`` constant): (0, 1), metric units.
        ``scale="relative"``: (lo, hi - lo) of the declared ``metric_range``, else of the finite
        utilities seen so far (any arm, retired ones included). Until two distinct finite utilities
        were seen every finite mean is the same value, so the unit cannot change a decision (D3RB
        never doubles, ED2RB keeps d = d_min, UCB orders by bonus only, EXP3 stays uniform); s = 1.
        """
        if getattr(self.cfg, "scale", "absolute") == "absolute":
            return 0.0, 1.0
        if self.metric_range is not None:
            lo, hi = self.metric_range
            return lo, hi - lo
        if self._hi > self._lo:
            return self._lo, self._hi - self._lo
        return (self._lo if math.isfinite(self._lo) else 0.0), 1.0

    def best_arm(self, rule: str | None = None) -> int | None:
        """Best live arm with a finite utility by ``rule`` (default ``default_rule``), None if none.

        "mean": highest running mean of step utilities. "paper": highest single-step utility (the
        authors' report). Ties go to the lowest index.
        """
        rule = self.default_rule if rule is None else rule
        if rule not in RULES:
            raise ValueError(f"rule must be one of {RULES}, got {rule!r}")
        return self._argmax_valued(self._mean if rule == "mean" else self._max)

    def best_arms(self) -> dict[str, dict | None]:
        """Every rule's best arm with its numbers: {rule: {"arm", "mean", "max", "pulls"} | None}.

        ``mean`` is the arm's running-mean estimate, ``max`` its highest single-step utility (the
        runner adds the arm's highest per-iteration task metric, which the selector never sees).
        """
        out: dict[str, dict | None] = {}
        for rule in RULES:
            k = self.best_arm(rule)
            out[rule] = None if k is None else {
                "arm": k, "mean": float(self._mean[k]), "max": float(self._max[k]), "pulls": int(self._pulls[k]),
            }  # fmt: skip
        return out

    def state(self) -> dict:
        """Per-arm internals for the history log (plain lists; the log writes inf/NaN as null, run_dir.json_safe)."""
        _, unit = self.metric_scale()
        return {
            "name": self.name,
            "mean": self._mean.tolist(),
            "pulls": self._pulls.tolist(),
            "count": self._count.tolist(),
            "retired": self._retired.tolist(),
            "unit": unit,
            **self._extra_state(),
        }

    def state_dict(self) -> dict:
        """Everything needed to resume exactly, RNG state included: plain Python lists and floats, inf and
        NaN kept as floats (the checkpoint is a torch.save pickle, not JSON)."""
        return {
            "name": self.name,
            "num_arms": self.num_arms,
            "seed": self.seed,
            "constants": asdict(self.cfg),
            "metric_range": None if self.metric_range is None else list(self.metric_range),
            "mean": self._mean.tolist(),
            "count": self._count.tolist(),
            "pulls": self._pulls.tolist(),
            "max": self._max.tolist(),
            "retired": self._retired.tolist(),
            "seen": [float(self._lo), float(self._hi)],
            "rng": self._rng.bit_generator.state,
            "extra": self._extra_state_dict(),
        }

    def load_state_dict(self, d: dict) -> None:
        """Restore from :meth:`state_dict` output; name and num_arms must match this selector."""
        if d["name"] != self.name or int(d["num_arms"]) != self.num_arms:
            raise ValueError(
                f"state is for {d['name']} with {d['num_arms']} arms, not {self.name} with {self.num_arms}"
            )
        if "seen" not in d:
            raise ValueError("selector state written before constants had a metric unit (no 'seen' range); "
                             "resume that run with the orso-warp version that wrote it")
        self.seed = int(d["seed"])
        self.cfg = self.Config(**d["constants"])
        self.metric_range = _check_range(d["metric_range"])
        self._mean = np.asarray(d["mean"], dtype=np.float64)
        self._count = np.asarray(d["count"], dtype=np.int64)
        self._pulls = np.asarray(d["pulls"], dtype=np.int64)
        self._max = np.asarray(d["max"], dtype=np.float64)
        self._retired = np.asarray(d["retired"], dtype=bool)
        self._lo, self._hi = (float(v) for v in d["seen"])
        self._rng = np.random.default_rng()
        self._rng.bit_generator.state = d["rng"]
        self._load_extra(d["extra"])

    # --- hooks for subclasses ---

    @abstractmethod
    def _select(self, pending: np.ndarray) -> int:
        """The selection rule; ``pending`` is an int array of shape (K,), zeros in single mode."""

    def _after_update(self, arm: int, utility: float, pulls: int) -> None:
        """Called after ``mean``/``count``/``pulls`` absorbed an update (utility may be NaN)."""

    def _on_retire(self, arm: int) -> None:
        """Called once when an arm is retired."""

    def _extra_state(self) -> dict:
        """Selector-specific per-arm internals for :meth:`state`."""
        return {}

    def _extra_state_dict(self) -> dict:
        """Selector-specific resume state; defaults to :meth:`_extra_state`."""
        return self._extra_state()

    def _load_extra(self, extra: dict) -> None:
        """Inverse of :meth:`_extra_state_dict`."""

    # --- shared helpers ---

    def _check_arm(self, arm: int) -> None:
        """Raise on an out-of-range arm index."""
        if not 0 <= arm < self.num_arms:
            raise ValueError(f"arm {arm} out of range [0, {self.num_arms})")

    @property
    def _alive(self) -> np.ndarray:
        """(K,) bool, arms that may still be selected."""
        return ~self._retired

    def _pick(self, mask: np.ndarray) -> int:
        """Uniformly random arm among ``mask``."""
        return int(self._rng.choice(np.flatnonzero(mask)))

    def _argmin_random(self, values: np.ndarray, mask: np.ndarray) -> int:
        """Argmin of ``values`` over ``mask``, ties (to 1e-12 relative) broken uniformly at random."""
        v = np.where(mask, values, np.inf)
        best = v[mask].min()
        # |v - best| <= 1e-12 |best| is np.isclose(v, best, rtol=1e-12, atol=0) without its overhead.
        ties = mask & (np.abs(v - best) <= 1e-12 * abs(best)) if math.isfinite(best) else mask & (v == best)
        return self._pick(ties)

    def _argmax_random(self, values: np.ndarray, mask: np.ndarray) -> int:
        """Argmax of ``values`` over ``mask`` with random tie-break."""
        return self._argmin_random(-values, mask)

    def _untried(self, pending: np.ndarray) -> np.ndarray:
        """(K,) bool, live arms with no pull yet, counting pending blocks as pulls."""
        return self._alive & (self._pulls + pending == 0)

    def _least_pulled(self, pending: np.ndarray) -> int:
        """Round robin with random order: a live arm with the fewest (pulls + pending)."""
        return self._argmin_random((self._pulls + pending).astype(np.float64), self._alive)

    def _argmax_valued(self, values: np.ndarray) -> int | None:
        """Lowest-index argmax of ``values`` over live arms with a finite utility, None if none."""
        mask = self._alive & (self._count > 0)
        if not mask.any():
            return None
        return int(np.argmax(np.where(mask, values, -np.inf)))
