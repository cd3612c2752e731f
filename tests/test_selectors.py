"""Behaviour tests of the reward-selection bandits (orso_warp.selectors): hand-computed rules,
round robin, retirement, resume, split mode and synthetic non-stationary learners."""

from __future__ import annotations

import json
import math
import pickle

import numpy as np
import pytest

from orso_warp.run_dir import json_safe
from orso_warp.selectors import (
    D3RB,
    ED2RB,
    ETC,
    EXP3,
    OPTIMISTIC_INIT,
    SELECTORS,
    UCB,
    BalancingConfig,
    EpsilonGreedy,
    Naive,
    RoundRobin,
    Selector,
    make_selector,
    weighted_step_utility,
)

ALL = sorted(SELECTORS)
NON_NAIVE = [n for n in ALL if n != "naive"]
PAPER = {"scale": "absolute", "c": 1.0, "d_min": 1.0}
"""The paper's D3RB/ED2RB constants, in metric units (the hand-computed rule tests use them)."""


def width(n: int, k: int, delta: float = 0.1) -> float:
    """D3RB confidence width b = sqrt(ln(K ln n / delta) / n), written out independently."""
    return math.sqrt(math.log(k * math.log(n) / delta) / n)


def split_step(sel: Selector, blocks: int) -> np.ndarray:
    """Ask for `blocks` arms one block at a time, as the split-mode loop does; returns pending."""
    pending = np.zeros(sel.num_arms, dtype=np.int64)
    for _ in range(blocks):
        pending[sel.select(pending)] += 1
    return pending


# --- weighted_step_utility -------------------------------------------------------------------------


def test_weighted_step_utility_hand_computed() -> None:
    # weights g^(L-1-j) with g = 0.5, L = 3: [0.25, 0.5, 1]
    assert weighted_step_utility([1.0, 2.0, 4.0], 0.5) == pytest.approx((0.25 + 1.0 + 4.0) / 1.75)
    # NaN entry dropped with its weight
    assert weighted_step_utility([1.0, math.nan, 4.0], 0.5) == pytest.approx((0.25 + 4.0) / 1.25)
    assert weighted_step_utility([1.0, 2.0, 6.0], 1.0) == pytest.approx(3.0)
    assert weighted_step_utility([7.0], 0.9) == pytest.approx(7.0)
    assert math.isnan(weighted_step_utility([math.nan, math.nan], 0.9))
    assert math.isnan(weighted_step_utility([], 0.9))
    with pytest.raises(ValueError):
        weighted_step_utility([1.0], -0.1)


# --- D3RB / ED2RB hand-computed ----------------------------------------------------------------------


def test_d3rb_width_doubling_and_phi_hand_computed() -> None:
    sel = D3RB(2, seed=0, **PAPER)
    b2 = width(2, 2)
    assert b2 == pytest.approx(1.146564, abs=1e-6)  # sqrt(ln(2 ln 2 / 0.1) / 2)
    sel.update(0, 10.0)
    sel.update(1, 0.0)
    sel.update(0, 10.0)  # arm 1 has n = 1: ln ln 1 undefined, test skipped
    st = sel.state()
    assert st["d"] == [1.0, 1.0] and st["b"] is None
    assert st["phi"] == pytest.approx([math.sqrt(2), 1.0])
    sel.update(1, 0.0)
    # arm 1: 0 + 1*sqrt(2)/2 + b2 = 1.853 < max(10 - b2, 0 - b2) = 8.853  ->  d_1 doubles
    st = sel.state()
    assert st["b"] == pytest.approx([b2, b2])
    assert st["d"] == [1.0, 2.0]
    assert st["phi"] == pytest.approx([math.sqrt(2), 2 * math.sqrt(2)])
    assert st["mean"] == [10.0, 0.0] and st["pulls"] == [2, 2]
    assert sel.select() == 0  # argmin phi
    # arm 0 played again: 10 + 1/sqrt(3) + c b3 > 8.85, no doubling; phi_0 = sqrt(3)
    sel.update(0, 10.0)
    assert sel.state()["d"] == [1.0, 2.0]
    assert sel.state()["phi"][0] == pytest.approx(math.sqrt(3))


def test_d3rb_no_doubling_when_gap_is_within_widths() -> None:
    sel = D3RB(2, seed=0, **PAPER)
    for u0, u1 in [(1.0, 0.0), (1.0, 0.0)]:
        sel.update(0, u0)
        sel.update(1, u1)
    # arm 1: 0 + sqrt(2)/2 + b2 = 1.85 > 1 - b2 = -0.15
    assert sel.state()["d"] == [1.0, 1.0]


def test_d3rb_skips_test_while_any_arm_has_fewer_than_two_values() -> None:
    sel = D3RB(3, seed=0, **PAPER | {"c": 0.1})
    for arm, u in [(0, 100.0), (0, 100.0), (1, 0.0), (2, 50.0), (2, 50.0)]:
        sel.update(arm, u)
    assert sel.state()["d"] == [1.0, 1.0, 1.0]  # arm 2 is far below arm 0, but arm 1 has n = 1
    sel.update(1, 0.0)  # now every n >= 2: arm 1 is far below arm 0's lower bound
    assert sel.state()["d"] == [1.0, 2.0, 1.0]


def test_d3rb_larger_c_prevents_doubling() -> None:
    sel = D3RB(2, seed=0, **PAPER | {"c": 10.0})
    for _ in range(2):
        sel.update(0, 10.0)
        sel.update(1, 0.0)
    # 0 + 0.707 + 10*1.147 = 12.17 > 10 - 11.47
    assert sel.state()["d"] == [1.0, 1.0]


def test_d3rb_tie_break_is_random() -> None:
    firsts = set()
    for seed in range(20):
        sel = D3RB(2, seed=seed)
        sel.update(0, 1.0)
        sel.update(1, 1.0)
        firsts.add(sel.select())  # phi = [1, 1]
    assert firsts == {0, 1}


def test_ed2rb_hand_computed() -> None:
    sel = ED2RB(2, seed=0, **PAPER)
    b2 = width(2, 2)
    sel.update(0, 10.0)  # first pull: d = d_min, phi = 1*sqrt(1) unclipped
    assert sel.state()["phi"] == pytest.approx([1.0, 0.0])
    sel.update(1, 0.0)
    sel.update(0, 10.0)  # widths undefined (arm 1 n = 1): d = 1, phi = clip(sqrt 2, 1, 2)
    assert sel.state()["phi"] == pytest.approx([math.sqrt(2), 1.0])
    sel.update(1, 0.0)
    # d_1 = max(1, sqrt(2) * ((10 - b2) - (0 + b2))), phi_1 = clip(d_1 sqrt 2, 1, 2) = 2
    d1 = math.sqrt(2) * (10 - 2 * b2)
    st = sel.state()
    assert st["d"] == pytest.approx([1.0, d1])
    assert st["phi"] == pytest.approx([math.sqrt(2), 2.0])
    assert sel.select() == 0


# --- the metric unit: relative constants --------------------------------------------------------------


def test_metric_scale_rules() -> None:
    sel = D3RB(3)
    assert sel.metric_scale() == (0.0, 1.0)  # nothing seen: any unit gives the same decisions
    sel.update(0, 5.0)
    sel.update(1, math.nan)
    assert sel.metric_scale() == (5.0, 1.0)  # one distinct value: every mean is the same
    sel.update(1, 2.0)
    sel.update(2, 4.0)
    assert sel.metric_scale() == (2.0, 3.0)  # observed range of finite utilities
    sel.update(2, -math.inf)  # a crash is not a metric value
    assert sel.metric_scale() == (2.0, 3.0) and sel.state()["unit"] == 3.0
    declared = D3RB(3, metric_range=(0, 500))
    declared.update(0, 7.0)
    declared.update(1, 9.0)
    assert declared.metric_scale() == (0.0, 500.0)  # the task's range wins over the observed one
    assert D3RB(3, scale="absolute", metric_range=(0, 500)).metric_scale() == (0.0, 1.0)
    assert ETC(3, metric_range=(0, 500)).metric_scale() == (0.0, 1.0)  # no constant to scale
    for bad in [(1.0, 1.0), (2.0, 1.0), (0.0, math.inf), (math.nan, 1.0)]:
        with pytest.raises(ValueError, match="metric_range"):
            D3RB(3, metric_range=bad)


def test_d3rb_relative_hand_computed() -> None:
    # Arms 0 and 1 alternate with utilities 1 and 0 (times m, plus o): the unit is s = m, so with
    # the defaults c = 0.3, d_min = 1 arm 1 is doubled when 1/sqrt(n) + 2 c b_n < 1, first at n = 5.
    c = BalancingConfig().c
    assert (c, BalancingConfig().d_min, BalancingConfig().scale) == (0.3, 1.0, "relative")
    first = next(n for n in range(2, 20) if 1 / math.sqrt(n) + 2 * c * width(n, 2) < 1)
    assert first == 5
    for m, o in [(1.0, 0.0), (500.0, 3.0), (0.01, -1.0)]:
        sel = D3RB(2, seed=0)
        for n in range(1, 7):
            sel.update(0, m + o)
            sel.update(1, o)
            assert sel.state()["d"] == ([1.0, 2.0] if n >= first else [1.0, 1.0]), (m, n)
    # the same rule with the paper's absolute constants and c = 0.3 on the unscaled utilities
    ab = D3RB(2, seed=0, scale="absolute", c=0.3, d_min=1.0)
    for _ in range(first):
        ab.update(0, 1.0)
        ab.update(1, 0.0)
    assert ab.state()["d"] == [1.0, 2.0]


def test_ed2rb_relative_hand_computed() -> None:
    # utilities 10, 0, 10, 0: s = 10; d_1 = max(d_min, sqrt 2 ((10 - c s b2) - (0 + c s b2)) / s)
    sel = ED2RB(2, seed=0)
    c, b2 = sel.cfg.c, width(2, 2)
    assert (c, sel.cfg.d_min) == (0.03, 1.0)
    for _ in range(2):
        sel.update(0, 10.0)
        sel.update(1, 0.0)
    d1 = math.sqrt(2) * (10 - 2 * c * 10 * b2) / 10
    st = sel.state()
    assert st["d"] == pytest.approx([1.0, d1]) and d1 > 1
    assert st["phi"] == pytest.approx([math.sqrt(2), min(d1 * math.sqrt(2), 2.0)])


def test_ucb_relative_bonus_is_in_range_units() -> None:
    # UCB1 with alpha = 1 on utilities of range 10 decides as absolute alpha = 1 on utilities / 10.
    seq = [(0, 1.0), (1, 0.0), (0, 1.0), (0, 1.0), (1, 1.0)]
    rel, ab = UCB(2, seed=0), UCB(2, seed=0, scale="absolute")
    for arm, u in seq:
        rel.update(arm, 10 * u + 4)
        ab.update(arm, u)
    for _ in range(6):
        arm = rel.select()
        assert arm == ab.select()
        rel.update(arm, 10.0 * (arm == 0) + 4)
        ab.update(arm, 1.0 * (arm == 0))


def learner_trace(name: str, seed: int, mult: float, offset: float, metric_range=None, **constants) -> list[int]:
    """Arms chosen on the learner problem (single and split steps, NaN and -inf utilities) when the
    selector sees offset + mult * utility."""
    sel = make_selector(name, 5, seed=seed, metric_range=metric_range, **constants)
    rng = np.random.default_rng(seed)
    n = np.zeros(5)
    out = []
    for t in range(150):
        pending = split_step(sel, 3) if t % 5 == 4 else np.eye(5, dtype=np.int64)[sel.select()]
        out.extend(np.repeat(np.arange(5), pending).tolist())
        for k in np.flatnonzero(pending):
            n[k] += pending[k]
            u = ASYMPTOTE[k] * (1 - math.exp(-n[k] / TAU[k])) + NOISE * rng.standard_normal()
            if t % 13 == 6:
                u = math.nan
            if k == 4 and n[k] >= 20:
                u = -math.inf  # arm 4's reward crashes
            sel.update(int(k), offset + mult * u, pulls=int(pending[k]))
    return out


@pytest.mark.parametrize("name", ["d3rb", "ed2rb", "ucb", "exp3"])
def test_default_selector_is_invariant_to_the_metric_units(name: str) -> None:
    for seed in range(3):
        base = learner_trace(name, seed, 1.0, 0.0)
        assert learner_trace(name, seed, 500.0, 3.0) == base
        assert learner_trace(name, seed, 0.01, -7.0) == base
        declared = learner_trace(name, seed, 1.0, 0.0, (0.0, 10.0))
        assert learner_trace(name, seed, 500.0, 3.0, (3.0, 5003.0)) == declared
    # absolute constants are not: the same run in other units takes other arms
    runs = [learner_trace(name, 0, m, 3.0, scale="absolute") for m in (0.01, 1.0, 500.0)]
    assert runs[0] != runs[1] or runs[1] != runs[2]


# --- other rules, hand-computed -----------------------------------------------------------------------


def test_ucb_hand_computed() -> None:
    sel = UCB(2, seed=0, scale="absolute", alpha=1.0)
    sel.update(0, 1.0)
    sel.update(1, 0.0)
    assert sel.select() == 0  # equal bonus sqrt(2 ln 2 / 1)
    sel.update(0, 1.0)
    sel.update(0, 1.0)
    sel.update(1, 1.0)
    # t = 5, n = [3, 2], mean = [1, 0.5]: 1 + sqrt(2 ln5 / 3) = 2.036 > 0.5 + sqrt(ln5) = 1.769
    ucb0 = 1.0 + math.sqrt(2 * math.log(5) / 3)
    ucb1 = 0.5 + math.sqrt(2 * math.log(5) / 2)
    assert ucb0 > ucb1 and sel.select() == 0
    sel.update(0, 1.0)
    sel.update(0, 1.0)  # t = 7, n = [5, 2]: 1.882 < 1.895, the bonus of the rarely played arm wins
    ucb0 = 1.0 + math.sqrt(2 * math.log(7) / 5)
    ucb1 = 0.5 + math.sqrt(2 * math.log(7) / 2)
    assert ucb1 > ucb0 and sel.select() == 1


def test_etc_explores_then_commits() -> None:
    sel = ETC(3, seed=0, n_explore=2)
    values = {0: 1.0, 1: 3.0, 2: 2.0}
    seen = []
    for _ in range(6):
        arm = sel.select()
        seen.append(arm)
        sel.update(arm, values[arm])
    assert sorted(seen) == [0, 0, 1, 1, 2, 2]
    for _ in range(10):
        arm = sel.select()
        assert arm == 1
        sel.update(arm, -5.0)  # committed: bad news does not move it
    sel.retire(1)
    assert sel.select() == 2  # recommit to the best remaining


def test_eps_greedy_extremes() -> None:
    greedy = EpsilonGreedy(3, seed=0, eps=0.0)
    for arm, u in [(0, 1.0), (1, 5.0), (2, 2.0)]:
        greedy.update(arm, u)
    assert {greedy.select() for _ in range(50)} == {1}
    uniform = EpsilonGreedy(3, seed=0, eps=1.0)
    for arm, u in [(0, 1.0), (1, 5.0), (2, 2.0)]:
        uniform.update(arm, u)
    counts = np.bincount([uniform.select() for _ in range(300)], minlength=3)
    assert counts.min() > 60


def test_exp3_probabilities_hand_computed() -> None:
    sel = EXP3(4, seed=0)
    assert sel.probabilities() == pytest.approx([0.25] * 4)
    sel.retire(3)
    p = sel.probabilities()
    assert p[3] == 0.0 and p.sum() == pytest.approx(1.0)
    assert p[:3].min() > 0 and p[:3] == pytest.approx([1 / 3] * 3)
    # absolute (the authors' raw gains): one update of 2.0 under p = [0.5, 0.5] gives S_0 = 4,
    # log w = eta S / K = [1, 0], p = (1 - eta) w / sum(w) + eta / K
    for scale, logw0 in (("absolute", 1.0), ("relative", 0.0)):
        sel = EXP3(2, seed=0, eta=0.5, scale=scale)
        sel.select()
        sel.update(0, 2.0)
        w = np.array([math.exp(logw0), 1.0])
        assert sel.probabilities() == pytest.approx(0.5 * w / w.sum() + 0.25)
    # relative: one value seen, so x = (u - lo) / s = 0; a second value 4.0 (under p = [0.5, 0.5]
    # again) sets lo = 2, s = 2: S = [4, 8], Z = [2, 2], log w = 0.5 (S - 2 Z) / (2 * 2) = [0, 0.5]
    sel = EXP3(2, seed=0, eta=0.5)
    sel.select()
    sel.update(0, 2.0)
    sel._p_step = np.array([0.5, 0.5])
    sel.update(1, 4.0)
    w = np.array([1.0, math.exp(0.5)])
    assert sel.probabilities() == pytest.approx(0.5 * w / w.sum() + 0.25)


def test_exp3_floor_keeps_exploring() -> None:
    sel = EXP3(3, seed=0, eta=0.3)
    for _ in range(200):
        arm = sel.select()
        sel.update(arm, 1.0 if arm == 0 else 0.0)
    p = sel.probabilities()
    assert p[0] > 0.75  # limit (1 - eta) + eta / K = 0.8
    assert p.min() >= 0.3 / 3 - 1e-12


def test_nan_utility_spends_pulls_but_keeps_estimate() -> None:
    sel = D3RB(2, seed=0)
    sel.update(0, math.nan)
    st = sel.state()
    assert st["pulls"] == [1, 0] and st["count"] == [0, 0]
    assert st["mean"][0] == OPTIMISTIC_INIT
    sel.update(0, 4.0, pulls=2)
    sel.update(0, 1.0)
    st = sel.state()
    assert st["pulls"] == [4, 0] and st["count"] == [3, 0]
    assert st["mean"][0] == pytest.approx((4.0 * 2 + 1.0) / 3)  # pull-weighted running mean
    assert sel.best_arm() == 0


# --- round robin, retirement ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", NON_NAIVE)
def test_round_robin_phase_visits_every_arm_once(name: str) -> None:
    for seed in range(3):
        sel = make_selector(name, 6, seed=seed)
        seen = []
        for _ in range(6):
            arm = sel.select()
            seen.append(arm)
            sel.update(arm, float(arm))
        assert sorted(seen) == list(range(6))


def test_round_robin_cycles_in_index_order() -> None:
    sel = RoundRobin(3)
    sel.retire(1)
    seq = []
    for _ in range(6):
        arm = sel.select()
        seq.append(arm)
        sel.update(arm, 0.0)
    assert seq == [0, 2, 0, 2, 0, 2]


@pytest.mark.parametrize("name", ALL)
def test_retired_arms_are_never_selected(name: str) -> None:
    kw = {"steps_per_arm": 3} if name == "naive" else {}
    sel = make_selector(name, 5, seed=1, **kw)
    sel.retire(0)
    sel.retire(2)
    rng = np.random.default_rng(0)
    # Arm 0 would be the best if it could play: retirement must win over the rule.
    for t in range(120):
        if t % 3 == 0:
            pending = split_step(sel, 4)
            assert pending[0] == 0 and pending[2] == 0
            for arm in np.flatnonzero(pending):
                sel.update(int(arm), float(rng.random()), pulls=int(pending[arm]))
        else:
            arm = sel.select()
            assert arm not in (0, 2)
            sel.update(arm, float(rng.random()))
    assert sel.best_arm() not in (0, 2)
    with pytest.raises(ValueError):
        sel.update(0, 1.0)


@pytest.mark.parametrize("name", ALL)
def test_minus_inf_retires(name: str) -> None:
    sel = make_selector(name, 3, seed=0)
    sel.update(1, 100.0)
    sel.update(1, -math.inf)
    st = sel.state()
    assert st["retired"] == [False, True, False]
    assert st["mean"][1] == -math.inf
    json.dumps(json_safe(st), allow_nan=False)  # the history row: non-finite values as null
    assert sel.best_arm() is None  # the only valued arm crashed
    for _ in range(30):
        arm = sel.select()
        assert arm != 1
        sel.update(arm, 1.0)
    sel.retire(0)
    sel.retire(2)
    with pytest.raises(RuntimeError):
        sel.select()


def test_update_validation() -> None:
    sel = D3RB(2)
    with pytest.raises(ValueError):
        sel.update(2, 1.0)
    with pytest.raises(ValueError):
        sel.update(0, 1.0, pulls=0)
    with pytest.raises(ValueError):
        sel.update(0, math.inf)
    with pytest.raises(ValueError):
        sel.select(np.array([1, -1]))
    with pytest.raises(ValueError):
        sel.select(np.zeros(3, dtype=int))


def test_best_arm_rules_hand_computed() -> None:
    sel = UCB(3)
    assert sel.best_arm() is None and sel.best_arms() == {"mean": None, "paper": None}
    for arm, u in [(0, 2.0), (1, 5.0), (1, 1.0), (2, 3.5), (2, 2.5)]:
        sel.update(arm, u)
    # means [2, 3, 3.0]: a tie between arms 1 and 2 goes to the lower index; maxima [2, 5, 3.5]
    assert sel.best_arm() == sel.best_arm("mean") == 1
    sel.update(2, 4.0)  # means [2, 3, 10 / 3]
    assert sel.best_arm("mean") == 2 and sel.best_arm("paper") == 1
    assert sel.best_arms() == {
        "mean": {"arm": 2, "mean": pytest.approx(10 / 3), "max": 4.0, "pulls": 3},
        "paper": {"arm": 1, "mean": 3.0, "max": 5.0, "pulls": 2},
    }
    json.dumps(json_safe(sel.best_arms()), allow_nan=False)
    sel.retire(1)  # a quarantined arm is never called best
    assert sel.best_arm("paper") == 2 and sel.best_arm("mean") == 2
    with pytest.raises(ValueError, match="rule"):
        sel.best_arm("eval")  # the runner's final evaluation is not a selector rule
    naive = Naive(3, steps_per_arm=2)
    for arm, u in [(0, 2.0), (0, 2.0), (1, 5.0), (1, 0.0), (2, 3.0), (2, 3.0)]:
        naive.update(arm, u)
    assert naive.best_arm() == naive.best_arm("paper") == 1  # highest max (5): Eureka's rule
    assert naive.best_arm("mean") == 2


# --- resume and determinism -------------------------------------------------------------------------------


def drive(sel: Selector, steps: int, rng: np.random.Generator) -> list[int]:
    """Alternate single and split steps with random utilities (some NaN); returns the arms chosen."""
    out = []
    for t in range(steps):
        if t % 4 == 3:
            pending = split_step(sel, 3)
            out.extend(np.repeat(np.arange(sel.num_arms), pending).tolist())
            for arm in np.flatnonzero(pending):
                sel.update(int(arm), float(rng.normal(arm, 1.0)), pulls=int(pending[arm]))
        else:
            arm = sel.select()
            out.append(arm)
            u = math.nan if t % 11 == 5 else float(rng.normal(arm, 1.0))
            sel.update(arm, u)
    return out


@pytest.mark.parametrize("name", ALL)
def test_state_dict_round_trip_reproduces_future(name: str) -> None:
    kw = {"steps_per_arm": 4} if name == "naive" else {}
    for metric_range in (None, (-1.0, 5.0)):
        a = make_selector(name, 4, seed=5, metric_range=metric_range, **kw)
        drive(a, 25, np.random.default_rng(1))
        a.retire(3)
        blob = pickle.dumps(a.state_dict())  # as the checkpoint holds it (torch.save pickles)
        b = make_selector(name, 4, seed=999, **kw)  # metric_range and the range seen come from the state
        b.load_state_dict(pickle.loads(blob))
        assert json_safe(b.state()) == json_safe(a.state()) and b.metric_range == a.metric_range  # NaN != NaN
        assert b.metric_scale() == a.metric_scale()
    assert drive(a, 60, np.random.default_rng(2)) == drive(b, 60, np.random.default_rng(2))
    with pytest.raises(ValueError):
        make_selector(name, 5, **kw).load_state_dict(pickle.loads(blob))
    old = {k: v for k, v in pickle.loads(blob).items() if k != "seen"}  # written before issue 13
    with pytest.raises(ValueError, match="metric unit"):
        make_selector(name, 4, **kw).load_state_dict(old)


@pytest.mark.parametrize("name", ALL)
def test_same_seed_same_run(name: str) -> None:
    runs = [drive(make_selector(name, 5, seed=7), 60, np.random.default_rng(0)) for _ in range(2)]
    assert runs[0] == runs[1]


def test_first_arm_is_random() -> None:
    assert len({D3RB(6, seed=s).select() for s in range(30)}) > 3


# --- split mode -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["d3rb", "ed2rb", "ucb", "exp3", "eps_greedy", "round_robin"])
def test_split_round_robin_phase_gives_distinct_untried_arms(name: str) -> None:
    sel = make_selector(name, 10, seed=0)
    pending = split_step(sel, 8)
    assert pending.max() == 1 and pending.sum() == 8
    for arm in np.flatnonzero(pending):
        sel.update(int(arm), 1.0)
    pending = split_step(sel, 2)  # the two untried arms come next
    assert set(np.flatnonzero(pending)) == set(range(10)) - set(np.flatnonzero(sel.state()["pulls"]))


def test_split_d3rb_balances_phi() -> None:
    sel = D3RB(4, seed=0)
    for arm in range(4):
        sel.update(arm, 1.0)
    assert split_step(sel, 8).tolist() == [2, 2, 2, 2]  # d equal: tentative sqrt(n) balances
    # Hand example: d = [1, 2], n = [2, 2]. Tentative phi_0 = sqrt(2 + p) stays below
    # phi_1 = 2 sqrt(2) = 2.83 for p <= 5, so five blocks all go to arm 0.
    sel = D3RB(2, seed=0, **PAPER)
    for _ in range(2):
        sel.update(0, 10.0)
        sel.update(1, 0.0)
    assert sel.state()["d"] == [1.0, 2.0]
    assert split_step(sel, 5).tolist() == [5, 0]


def test_split_other_rules() -> None:
    rr = RoundRobin(3)
    assert split_step(rr, 8).tolist() == [3, 3, 2]
    etc = ETC(3, seed=0, n_explore=3)
    assert sorted(split_step(etc, 8).tolist()) == [2, 3, 3]
    naive = Naive(4, steps_per_arm=5)
    assert split_step(naive, 8).tolist() == [5, 3, 0, 0]
    ucb = UCB(3, seed=0)
    for arm in range(3):
        ucb.update(arm, 0.0)
    assert split_step(ucb, 9).tolist() == [3, 3, 3]  # equal means: tentative pulls shrink bonuses


def test_split_exp3_draws_from_the_step_distribution() -> None:
    sel = EXP3(3, seed=0, eta=0.5)
    for _ in range(300):
        arm = sel.select()
        sel.update(arm, 1.0 if arm == 2 else 0.0)
    p = sel.probabilities()
    counts = sum(split_step(sel, 8) for _ in range(100))
    assert counts / counts.sum() == pytest.approx(p, abs=0.05)


# --- synthetic non-stationary learners --------------------------------------------------------------------

# u_k(n) = a_k (1 - exp(-n / tau_k)) + noise, n = the arm's own pull count (a learner improves only
# when trained). Arm 0 has the highest asymptote but is the slowest starter.
ASYMPTOTE = np.array([10.0, 6.0, 5.0, 4.0, 3.0])
TAU = np.array([5.0, 1.0, 2.0, 2.0, 3.0])
NOISE = 0.5


def learner_run(sel: Selector, steps: int, seed: int) -> np.ndarray:
    """Play `steps` single-mode selection steps on the learners; returns pulls per arm."""
    rng = np.random.default_rng(100 + seed)
    n = np.zeros(len(ASYMPTOTE), dtype=np.int64)
    for _ in range(steps):
        k = sel.select()
        u = ASYMPTOTE[k] * (1 - math.exp(-n[k] / TAU[k])) + NOISE * rng.standard_normal()
        n[k] += 1
        sel.update(k, u)
    return n


def test_learner_bandit_is_non_stationary_with_a_slow_best_arm() -> None:
    curve = ASYMPTOTE[:, None] * (1 - np.exp(-np.arange(1, 4)[None, :] / TAU[:, None]))
    assert curve[1].max() > curve[0].max()  # after 1-3 pulls the fast arm 1 leads
    assert ASYMPTOTE.argmax() == 0 and TAU.argmax() == 0


@pytest.mark.parametrize("name", ["d3rb", "ed2rb"])
def test_balancing_concentrates_on_best_learner(name: str) -> None:
    # The constants are in units of the utility range (~12 here): the default c = 0.3 is ~3.6
    # utility units, where the old absolute c = 1 was ~0.08 of the range, so D3RB spreads longer
    # before it commits (share ~0.23 at 200 steps, round robin is 0.2) and does not lock onto fast
    # plateaus (docs/selection.md). Over 1000 steps (a B = 10 budget) and 40 seeds the best arm's
    # share is 0.74..0.77 (D3RB) and 0.73..0.75 (ED2RB); demand 0.65.
    for seed in range(4):
        pulls = learner_run(make_selector(name, 5, seed=seed), 1000, seed)
        assert pulls[0] / 1000 > 0.65, pulls
        assert pulls[0] == pulls.max()


def test_exp3_concentrates_on_best_learner_over_a_longer_horizon() -> None:
    # EXP3 with eta = 0.1 moves log-weights by eta/K per step per unit of normalised gap, so at
    # T = 200 it is still spread out (best share ~0.3); at T = 1000 (a B = 10 ORSO budget) it is not.
    shares = [learner_run(EXP3(5, seed=seed), 1000, seed)[0] / 1000 for seed in range(3)]
    assert min(shares) > 0.45, shares
    assert np.mean(shares) > 0.55, shares


def test_naive_spends_budget_evenly_then_keeps_best() -> None:
    spa = 20
    sel = Naive(5, seed=0, steps_per_arm=spa)
    rng = np.random.default_rng(0)
    n = np.zeros(5, dtype=np.int64)
    for t in range(5 * spa):
        arm = sel.select()
        assert arm == t // spa  # arm 0 for its whole turn, then arm 1, ...
        u = ASYMPTOTE[arm] * (1 - math.exp(-n[arm] / TAU[arm])) + NOISE * rng.standard_normal()
        n[arm] += 1
        sel.update(arm, u)
        done = np.asarray(sel.state()["pulls"])
        tried = done > 0
        # every finished arm has exactly steps_per_arm; only the current one is partial
        assert set(done[tried][:-1].tolist()) <= {spa} and done.max() - done[tried].min() < spa
    assert sel.state()["pulls"] == [spa] * 5
    best = sel.best_arm()
    assert best == 0
    assert {sel.select() for _ in range(10)} == {best}


def test_naive_retired_arm_forfeits_its_turn() -> None:
    sel = Naive(3, steps_per_arm=4)
    sel.update(sel.select(), 1.0)
    sel.update(0, -math.inf)
    assert sel.select() == 1


# --- construction errors ------------------------------------------------------------------------------------


def test_make_selector_names_and_errors() -> None:
    assert set(SELECTORS) == {"d3rb", "ed2rb", "exp3", "ucb", "etc", "eps_greedy", "round_robin", "naive"}
    for name, cls in SELECTORS.items():
        sel = make_selector(name, 3, seed=1)
        assert isinstance(sel, cls) and sel.name == name and sel.num_arms == 3
    assert make_selector("ucb", 2, alpha=0.5).cfg.alpha == 0.5
    assert make_selector("d3rb", 2, metric_range=None, scale="absolute").cfg.scale == "absolute"
    assert make_selector("ed2rb", 2, metric_range=(0, 500)).metric_range == (0.0, 500.0)
    with pytest.raises(ValueError, match="valid names.*d3rb"):
        make_selector("thompson", 3)
    bad = [
        ("d3rb", {"c": -1.0}),
        ("d3rb", {"c": 0.0}),
        ("ed2rb", {"delta": 1.0}),
        ("d3rb", {"d_min": 0.0}),
        ("eps_greedy", {"eps": 1.5}),
        ("eps_greedy", {"eps": -0.1}),
        ("exp3", {"eta": 0.0}),
        ("ucb", {"alpha": -1.0}),
        ("etc", {"n_explore": 0}),
        ("naive", {"steps_per_arm": 0}),
        ("d3rb", {"eta": 0.1}),  # a constant of another selector
        ("d3rb", {"scale": "metric"}),
        ("ucb", {"scale": "Absolute"}),
        ("exp3", {"scale": 1.0}),
        ("etc", {"scale": "absolute"}),  # no constant that adds to a mean
    ]
    for name, kw in bad:
        with pytest.raises(ValueError):
            make_selector(name, 3, **kw)
    for k in (0, -2):
        with pytest.raises(ValueError):
            make_selector("d3rb", k)
