"""Reward-selection bandits: which arm (reward candidate) gets the next slice of compute.

Every selector sees only per-arm utilities (the task-metric estimate of one selection step, "wacs",
see :func:`weighted_step_utility`) and pull counts. The ORSO loop drives them as::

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

Conventions shared by all selectors:

- ``pulls[k]`` counts blocks of compute given to arm k (an update with ``pulls=m`` adds m).
- ``mean[k]`` is the pull-weighted running mean of the finite utilities arm k received. It starts at
  the paper's optimistic 1e5; the first finite utility replaces it (the prior has weight zero).
- ``count[k]`` counts the pulls that carried a finite utility. A NaN utility (no episode ended during
  the step, so the task metric is unknown) spends compute (``pulls``) but leaves ``mean``/``count``
  untouched. Confidence widths use ``count``; balancing potentials and round robin use ``pulls``.
- A utility of -inf (the reward code crashed) retires the arm: it is never selected again.
- Constants are in utility units where they add to a mean (D3RB/ED2RB ``c``, UCB ``alpha``); EXP3
  rescales utilities itself (see :class:`EXP3`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar

import numpy as np

OPTIMISTIC_INIT = 1e5
"""Initial estimate of every arm (the authors' optimistic start)."""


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


# --- JSON helpers: floats may be +-inf or NaN, which strict JSON cannot hold. ---------------------


def _enc(a: np.ndarray) -> list:
    """Array -> JSON-safe list; non-finite floats become the strings 'inf', '-inf', 'nan'."""
    if a.dtype.kind == "f":
        return [float(v) if math.isfinite(v) else str(float(v)) for v in a.tolist()]
    return a.tolist()


def _dec(v: list, dtype: type) -> np.ndarray:
    """Inverse of :func:`_enc`."""
    if dtype is np.float64:
        return np.array([float(x) for x in v], dtype=np.float64)
    return np.array(v, dtype=dtype)


def _enc_float(v: float) -> float | str:
    """Scalar version of :func:`_enc`."""
    return float(v) if math.isfinite(v) else str(float(v))


# --- Base class -----------------------------------------------------------------------------------


@dataclass
class NoConstants:
    """Constants of a selector that has none."""

    def validate(self) -> None:
        """Nothing to check."""


class Selector(ABC):
    """A K-armed bandit over reward candidates; pure numpy, deterministic given its seed.

    Subclasses set ``name`` and ``Config`` (a dataclass of constants with ``validate()``), and
    implement ``_select``; they may hook ``_after_update`` / ``_on_retire`` and extend the state.
    """

    name: ClassVar[str] = "selector"
    Config: ClassVar[type] = NoConstants

    num_arms: int
    """K, the number of arms."""
    seed: int
    """Seed of the selector's own numpy Generator (tie-breaks, first arm, sampling)."""
    cfg: Any
    """The constants, an instance of ``Config``."""

    def __init__(self, num_arms: int, seed: int = 0, **constants: Any) -> None:
        """Build a fresh selector; ``constants`` are the fields of ``Config`` (unknown names raise)."""
        if int(num_arms) != num_arms or num_arms < 1:
            raise ValueError(f"num_arms must be an integer >= 1, got {num_arms}")
        valid = [f.name for f in fields(self.Config)]
        unknown = sorted(set(constants) - set(valid))
        if unknown:
            raise ValueError(f"{self.name}: unknown constants {unknown}; valid: {valid}")
        self.cfg = self.Config(**constants)
        self.cfg.validate()
        self.num_arms = int(num_arms)
        self.seed = int(seed)
        self._rng = np.random.default_rng(seed)
        k = self.num_arms
        self._mean = np.full(k, OPTIMISTIC_INIT, dtype=np.float64)
        self._count = np.zeros(k, dtype=np.int64)
        self._pulls = np.zeros(k, dtype=np.int64)
        self._max = np.full(k, -np.inf, dtype=np.float64)
        self._retired = np.zeros(k, dtype=bool)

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
        self._after_update(arm, u, pulls)

    def retire(self, arm: int) -> None:
        """Quarantine an arm: it is never selected again and is excluded from ``best_arm``."""
        self._check_arm(arm)
        if not self._retired[arm]:
            self._retired[arm] = True
            self._on_retire(arm)

    def best_arm(self) -> int | None:
        """Argmax of ``mean`` over non-retired arms with at least one finite utility (None if none)."""
        return self._argmax_valued(self._mean)

    def state(self) -> dict:
        """JSON-serializable per-arm internals for the history log."""
        return {
            "name": self.name,
            "mean": _enc(self._mean),
            "pulls": _enc(self._pulls),
            "count": _enc(self._count),
            "retired": _enc(self._retired),
            **self._extra_state(),
        }

    def state_dict(self) -> dict:
        """Everything needed to resume exactly (JSON-serializable, RNG state included)."""
        return {
            "name": self.name,
            "num_arms": self.num_arms,
            "seed": self.seed,
            "constants": asdict(self.cfg),
            "mean": _enc(self._mean),
            "count": _enc(self._count),
            "pulls": _enc(self._pulls),
            "max": _enc(self._max),
            "retired": _enc(self._retired),
            "rng": self._rng.bit_generator.state,
            "extra": self._extra_state_dict(),
        }

    def load_state_dict(self, d: dict) -> None:
        """Restore from :meth:`state_dict` output; name and num_arms must match this selector."""
        if d["name"] != self.name or int(d["num_arms"]) != self.num_arms:
            raise ValueError(
                f"state is for {d['name']} with {d['num_arms']} arms, not {self.name} with {self.num_arms}"
            )
        self.seed = int(d["seed"])
        self.cfg = self.Config(**d["constants"])
        self._mean = _dec(d["mean"], np.float64)
        self._count = _dec(d["count"], np.int64)
        self._pulls = _dec(d["pulls"], np.int64)
        self._max = _dec(d["max"], np.float64)
        self._retired = _dec(d["retired"], bool)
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
        ties = mask & np.isclose(v, best, rtol=1e-12, atol=0.0) if math.isfinite(best) else mask & (v == best)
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


# --- Regret balancing -----------------------------------------------------------------------------


@dataclass
class BalancingConfig:
    """Constants of D3RB / ED2RB (Dann, Gentile, Pacchiano 2023)."""

    c: float = 1.0
    """Exploration constant multiplying the confidence width, in utility units (paper: c > 0)."""
    delta: float = 0.1
    """Failure probability inside the confidence width (paper value)."""
    d_min: float = 1.0
    """Initial / smallest regret coefficient d_i (paper value)."""

    def validate(self) -> None:
        """Reject constants outside the algorithm's domain."""
        if not self.c > 0:
            raise ValueError(f"c must be > 0, got {self.c}")
        if not 0 < self.delta < 1:
            raise ValueError(f"delta must be in (0, 1), got {self.delta}")
        if not self.d_min > 0:
            raise ValueError(f"d_min must be > 0, got {self.d_min}")


class _Balancing(Selector):
    """Shared machinery of D3RB and ED2RB: per-arm d_i and potential phi_i, play argmin phi."""

    Config = BalancingConfig

    def __init__(self, num_arms: int, seed: int = 0, **constants: Any) -> None:
        """See :class:`Selector`; constants are :class:`BalancingConfig` fields."""
        super().__init__(num_arms, seed, **constants)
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
        return {"d": _enc(self._d), "phi": _enc(self._phi), "b": None if b is None else _enc(b)}

    def _extra_state_dict(self) -> dict:
        """d and phi."""
        return {"d": _enc(self._d), "phi": _enc(self._phi)}

    def _load_extra(self, extra: dict) -> None:
        """Restore d and phi."""
        self._d = _dec(extra["d"], np.float64)
        self._phi = _dec(extra["phi"], np.float64)


class D3RB(_Balancing):
    """Data-driven regret balancing, ORSO's default selector.

    After playing arm i: if mean_i + d_i sqrt(n_i)/n_i + c b_i < max_j (mean_j - c b_j) then d_i is
    doubled (arm i under-performs its claimed regret bound); phi_i = d_i sqrt(n_i). Next arm: round
    robin until every arm was played once, then argmin_j phi_j with random tie-break. The test is
    skipped while any live arm has fewer than two valued pulls (see ``_widths``).
    """

    name = "d3rb"

    def _after_update(self, arm: int, utility: float, pulls: int) -> None:
        """Misspecification test (may double d_i), then phi_i = d_i sqrt(pulls_i)."""
        b = self._widths()
        if b is not None:
            c, n = self.cfg.c, float(self._count[arm])
            lhs = self._mean[arm] + self._d[arm] * math.sqrt(n) / n + c * b[arm]
            rhs = float(np.max((self._mean - c * b)[self._alive]))
            if lhs < rhs:
                self._d[arm] *= 2.0
        self._phi[arm] = self._d[arm] * math.sqrt(self._pulls[arm])


class ED2RB(_Balancing):
    """Estimating data-driven regret balancing: d_i estimated from the gap instead of doubled.

    After playing arm i: d_i = max(d_min, sqrt(n_i) (max_j(mean_j - c b_j) - (mean_i + c b_i))),
    phi_i = clip(d_i sqrt(n_i), phi_i, 2 phi_i) (monotone, at most doubling per update; the first
    pull sets phi_i unclipped since there is no previous value). d_i = d_min while any count < 2.
    """

    name = "ed2rb"

    def _after_update(self, arm: int, utility: float, pulls: int) -> None:
        """Estimate d_i from the gap to the best lower bound, then move phi_i within [phi, 2 phi]."""
        b = self._widths()
        d_min = self.cfg.d_min
        if b is None:
            d = d_min
        else:
            c = self.cfg.c
            first = float(np.max((self._mean - c * b)[self._alive]))
            second = self._mean[arm] + c * b[arm]
            d = max(d_min, math.sqrt(self._count[arm]) * (first - second))
        self._d[arm] = d
        target = d * math.sqrt(self._pulls[arm])
        old = self._phi[arm]
        self._phi[arm] = target if old == 0.0 else min(max(target, old), 2.0 * old)


# --- Classic bandits ------------------------------------------------------------------------------


@dataclass
class EXP3Config:
    """Constants of EXP3."""

    eta: float = 0.1
    """Exploration mix and learning rate (Auer et al.'s gamma), in (0, 1]."""

    def validate(self) -> None:
        """eta must be a probability mix weight."""
        if not 0 < self.eta <= 1:
            raise ValueError(f"eta must be in (0, 1], got {self.eta}")


class EXP3(Selector):
    """EXP3 with importance-weighted gains measured in units of the utility range seen so far.

    Rule (orso.md): xhat_i = u / p_i, w_i <- w_i exp(eta xhat_i / K), p = (1-eta) w/sum(w) + eta/K;
    round robin first, then sample from p.

    Scale: task metrics come in arbitrary units and offsets (speed ~1, episode length 400..1000), so a
    raw gain makes eta meaningless (the authors' exp overflows and is clipped at 1e100). We feed EXP3
    x = (u - lo) / (hi - lo) in [0, 1], lo/hi = smallest/largest finite utility seen so far, which is
    EXP3's textbook reward range and makes the selector invariant to affine changes of the metric.
    So that past and present gains share units when lo/hi move, we keep the raw sums
    S_i = sum pulls u / p_i and Z_i = sum pulls / p_i and form log w_i = eta (S_i - lo Z_i) / (K (hi - lo))
    at use time; p is a softmax of log w, so no clip is needed. Retired arms get p = 0 and the eta
    floor is shared among live arms. Split mode draws every block of a step from the same p (the one
    at the step's first select); an update for ``pulls`` blocks counts as that many draws.

    With eta = 0.1 EXP3 learns slowly (log-weight gap grows by eta/K per step per unit of normalised
    gap), so it needs on the order of K / (eta * gap) steps to concentrate.
    """

    name = "exp3"
    Config = EXP3Config

    def __init__(self, num_arms: int, seed: int = 0, **constants: Any) -> None:
        """See :class:`Selector`; constants are :class:`EXP3Config` fields."""
        super().__init__(num_arms, seed, **constants)
        self._sum_u = np.zeros(self.num_arms)
        self._sum_n = np.zeros(self.num_arms)
        self._lo = math.inf
        self._hi = -math.inf
        self._p_step: np.ndarray | None = None

    def probabilities(self) -> np.ndarray:
        """(K,) current sampling distribution p (zero on retired arms)."""
        eta, alive = self.cfg.eta, self._alive
        logw = self._logw()
        w = np.where(alive, np.exp(logw - logw[alive].max()), 0.0)
        return np.where(alive, (1.0 - eta) * w / w.sum() + eta / alive.sum(), 0.0)

    def _logw(self) -> np.ndarray:
        """(K,) log-weights eta * (normalised importance-weighted gain) / K."""
        span = self._hi - self._lo
        if not span > 0:
            return np.zeros(self.num_arms)  # fewer than two distinct utilities: nothing to rank yet
        return self.cfg.eta * (self._sum_u - self._lo * self._sum_n) / (self.num_arms * span)

    def _select(self, pending: np.ndarray) -> int:
        """Round robin (random order) until every live arm was played, then a draw from p."""
        if pending.sum() == 0 or self._p_step is None:
            self._p_step = self.probabilities()
        untried = self._untried(pending)
        if untried.any():
            return self._pick(untried)
        return int(self._rng.choice(self.num_arms, p=self._p_step))

    def _after_update(self, arm: int, utility: float, pulls: int) -> None:
        """Add the importance-weighted gain under the step's p and widen the utility range."""
        if math.isnan(utility):
            return
        p = self._p_step if self._p_step is not None else self.probabilities()
        self._lo = min(self._lo, utility)
        self._hi = max(self._hi, utility)
        self._sum_u[arm] += pulls * utility / p[arm]
        self._sum_n[arm] += pulls / p[arm]

    def _on_retire(self, arm: int) -> None:
        """Drop the retired arm from the cached step distribution (renormalise the rest)."""
        if self._p_step is not None:
            q = self._p_step.copy()
            q[arm] = 0.0
            self._p_step = q / q.sum() if q.sum() > 0 else None

    def _extra_state(self) -> dict:
        """p, w normalised to max 1, and the utility range."""
        alive = self._alive
        if not alive.any():
            return {"p": _enc(np.zeros(self.num_arms)), "w": _enc(np.zeros(self.num_arms))}
        logw = self._logw()
        w = np.where(alive, np.exp(logw - logw[alive].max()), 0.0)
        return {"p": _enc(self.probabilities()), "w": _enc(w), "lo": _enc_float(self._lo), "hi": _enc_float(self._hi)}

    def _extra_state_dict(self) -> dict:
        """Raw gain sums, utility range and the cached step distribution."""
        return {
            "sum_u": _enc(self._sum_u),
            "sum_n": _enc(self._sum_n),
            "lo": _enc_float(self._lo),
            "hi": _enc_float(self._hi),
            "p_step": None if self._p_step is None else _enc(self._p_step),
        }

    def _load_extra(self, extra: dict) -> None:
        """Restore gain sums, range and cached p."""
        self._sum_u = _dec(extra["sum_u"], np.float64)
        self._sum_n = _dec(extra["sum_n"], np.float64)
        self._lo = float(extra["lo"])
        self._hi = float(extra["hi"])
        self._p_step = None if extra["p_step"] is None else _dec(extra["p_step"], np.float64)


@dataclass
class UCBConfig:
    """Constants of UCB."""

    alpha: float = 1.0
    """Bonus multiplier, in utility units (UCB1 with rewards in [0, 1] is alpha = 1)."""

    def validate(self) -> None:
        """alpha must be non-negative (0 is greedy)."""
        if not self.alpha >= 0:
            raise ValueError(f"alpha must be >= 0, got {self.alpha}")


class UCB(Selector):
    """UCB1: argmax mean_i + alpha sqrt(2 ln t / n_i), t = pulls so far; untried arms first.

    Pending blocks count as tentative pulls in both n_i and t, so a split step spreads over arms
    whose bonus would win after the earlier blocks.
    """

    name = "ucb"
    Config = UCBConfig

    def _select(self, pending: np.ndarray) -> int:
        """Untried (random order) first, then the highest upper confidence bound."""
        untried = self._untried(pending)
        if untried.any():
            return self._pick(untried)
        n = (self._count + pending).astype(np.float64)
        t = max(1.0, float(self._pulls.sum() + pending.sum()))
        with np.errstate(divide="ignore"):
            # An arm whose pulls all gave NaN has n = 0: infinite bonus, it has told us nothing yet.
            bonus = np.where(n > 0, self.cfg.alpha * np.sqrt(2.0 * math.log(t) / np.maximum(n, 1.0)), np.inf)
        return self._argmax_random(self._mean + bonus, self._alive)


@dataclass
class ETCConfig:
    """Constants of explore-then-commit."""

    n_explore: int = 3
    """Pulls per arm in the exploration phase."""

    def validate(self) -> None:
        """At least one exploration pull per arm."""
        if int(self.n_explore) != self.n_explore or self.n_explore < 1:
            raise ValueError(f"n_explore must be an integer >= 1, got {self.n_explore}")


class ETC(Selector):
    """Explore-then-commit: round robin until each live arm has n_explore pulls, then argmax mean forever.

    The commitment is made once, from the means when exploration really ends (pending blocks do
    not count; a tentative argmax is used for them); a retired committed arm triggers a recommit.
    """

    name = "etc"
    Config = ETCConfig

    def __init__(self, num_arms: int, seed: int = 0, **constants: Any) -> None:
        """See :class:`Selector`; constants are :class:`ETCConfig` fields."""
        super().__init__(num_arms, seed, **constants)
        self._committed = -1

    def _select(self, pending: np.ndarray) -> int:
        """Least-pulled live arm while exploring, else the committed arm."""
        alive, k = self._alive, self.cfg.n_explore
        if (self._pulls + pending)[alive].min() < k:
            return self._least_pulled(pending)
        if self._committed < 0 or self._retired[self._committed]:
            arm = self._argmax_random(self._mean, alive)
            if self._pulls[alive].min() < k:
                return arm  # exploration ends only once the pending blocks report back
            self._committed = arm
        return self._committed

    def _extra_state(self) -> dict:
        """The committed arm (-1 while exploring)."""
        return {"committed": self._committed}

    def _load_extra(self, extra: dict) -> None:
        """Restore the commitment."""
        self._committed = int(extra["committed"])


@dataclass
class EpsilonGreedyConfig:
    """Constants of epsilon-greedy."""

    eps: float = 0.1
    """Probability of a uniformly random live arm."""

    def validate(self) -> None:
        """eps is a probability."""
        if not 0 <= self.eps <= 1:
            raise ValueError(f"eps must be in [0, 1], got {self.eps}")


class EpsilonGreedy(Selector):
    """Untried arms first, then argmax mean with prob 1-eps, else a uniform live arm.

    Pending blocks only matter for the untried phase (a greedy rule has no count to spread by).
    """

    name = "eps_greedy"
    Config = EpsilonGreedyConfig

    def _select(self, pending: np.ndarray) -> int:
        """Untried first, then explore with probability eps, else exploit."""
        untried = self._untried(pending)
        if untried.any():
            return self._pick(untried)
        if self._rng.random() < self.cfg.eps:
            return self._pick(self._alive)
        return self._argmax_random(self._mean, self._alive)


class RoundRobin(Selector):
    """Cycle through live arms in index order (fewest pulls + pending first, lowest index on ties)."""

    name = "round_robin"

    def _select(self, pending: np.ndarray) -> int:
        """Lowest-index live arm with the fewest pulls, pending included."""
        load = np.where(self._alive, self._pulls + pending, np.iinfo(np.int64).max)
        return int(np.argmin(load))


@dataclass
class NaiveConfig:
    """Constants of the Eureka-style naive baseline."""

    steps_per_arm: int = 100
    """Pulls (selection-step blocks) per arm = one full training; 100 since a step is n_iters // 100."""

    def validate(self) -> None:
        """At least one pull per arm."""
        if int(self.steps_per_arm) != self.steps_per_arm or self.steps_per_arm < 1:
            raise ValueError(f"steps_per_arm must be an integer >= 1, got {self.steps_per_arm}")


class Naive(Selector):
    """Eureka-style: train arm 0 for steps_per_arm pulls, then arm 1, ...; then keep the best.

    Best = highest max utility seen (Eureka keeps the run with the best task score). A retired arm
    forfeits the rest of its turn. Pending blocks fill the current arm's turn before the next one.
    """

    name = "naive"
    Config = NaiveConfig

    def _select(self, pending: np.ndarray) -> int:
        """The first live arm (index order) whose turn is not full, else the best arm."""
        load = self._pulls + pending
        for k in range(self.num_arms):
            if self._alive[k] and load[k] < self.cfg.steps_per_arm:
                return k
        best = self.best_arm()
        # Every live arm gave only NaN utilities: nothing to rank, keep spreading compute.
        return best if best is not None else self._least_pulled(pending)

    def best_arm(self) -> int | None:
        """Argmax of the max utility seen over live arms with a finite utility (None if none)."""
        return self._argmax_valued(self._max)

    def _extra_state(self) -> dict:
        """Max utility per arm."""
        return {"max": _enc(self._max)}

    def _extra_state_dict(self) -> dict:
        """Max is already in the base state."""
        return {}


SELECTORS: dict[str, type[Selector]] = {
    cls.name: cls for cls in (D3RB, ED2RB, EXP3, UCB, ETC, EpsilonGreedy, RoundRobin, Naive)
}
"""Registry of selector names accepted by :func:`make_selector`."""


def make_selector(name: str, num_arms: int, seed: int = 0, **kwargs: Any) -> Selector:
    """Build a selector by name ("d3rb", "ed2rb", "exp3", "ucb", "etc", "eps_greedy", "round_robin", "naive")."""
    try:
        cls = SELECTORS[name]
    except KeyError:
        raise ValueError(f"unknown selector {name!r}; valid names: {sorted(SELECTORS)}") from None
    return cls(num_arms, seed, **kwargs)
