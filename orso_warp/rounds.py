"""Iterative improvement inside one ORSO run: when a new candidate set is due, and how it is built.

The loop (``orso.py``) keeps one candidate set (a *round*) at a time. Before every selection step it
asks :func:`round_trigger` whether the current set is done; if so, and rounds and budget remain, it
builds a new set of K candidates here (:func:`build_parametric_set` / :func:`build_llm_set`), half
from scratch and half conditioned on the best candidate so far, validates them through the same
sandbox path as the first set (``candidates.validator_for``), and replaces every arm by a fresh
learner on a new candidate.

Triggers (checked in this order; the first that holds starts a new set):

``"n_iters"``
    Some arm's policy has had a full training: ``ArmStats.iterations >= n_iters``. (Selector
    ``naive``, Eureka-style: every live arm has had its full training.)
``"regret"``
    Only from round 1 on; the paper's test (orso.md), per PPO iteration. Let the *best-so-far* be the
    best arm of the earlier rounds (``Orso.best_overall``), ``b = (b_1, ..., b_L)`` its learning
    curve (the finite per-iteration task-metric values cs_j it had) and ``ms = max(b)``. For a live
    arm i of the current set with finite per-iteration values ``cs_1..cs_n`` (``n = n_i >= 1``, the
    iterations it trained; NaN/inf entries are skipped) define its regret against that curve,
    iteration for iteration from the start of training (the curve held at its last value past its
    end)::

        R_i = sum_{j=1..n} (b_min(j, L) - cs_j)

    The trigger fires when there is at least one live arm and *every* live arm has ``n_i >= 1``,
    ``R_i > |ms| * sqrt(n_i)`` and ``max_j cs_j <= ms`` (none beats the best-so-far max score).
    For ms >= 0 this is the paper's ``ms * sqrt(n_i)``; |ms| keeps the threshold positive on
    metrics that are negative (a distance to minimise), where ms * sqrt(n_i) <= 0 would fire on any
    arm that merely trails. In split mode j counts the iterations in which the arm had slots.
``"all_quarantined"``
    Every arm of the current set was quarantined (its reward code failed in training).

Folders: round 0 is ``RUN_DIR/candidates/`` (unchanged layout), round r > 0 is
``RUN_DIR/candidates/round<r>/`` with the same files (``<name>.py``, ``rejected/``,
``validation.json`` with ``num_arms``, ``candidates.json`` manifest with each candidate's origin,
params, ``role`` = scratch | around_best and ``parent``). Arm checkpoints of round r > 0 go to
``RUN_DIR/arms/round<r>/``. The best-so-far's code and checkpoint are copied to ``RUN_DIR/best/``.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from orso_warp import checkpoint
from orso_warp.generate import Candidate, write_candidate_set
from orso_warp.run_dir import RunDir, atomic_write_json, json_safe

log = logging.getLogger(__name__)

# -- folders ------------------------------------------------------------------------------------------


def candidates_dir(rd: RunDir, r: int) -> Path:
    """Candidate folder of round ``r`` (round 0: ``RUN_DIR/candidates/`` itself)."""
    return rd.candidates if r == 0 else rd.candidates / f"round{r}"


def arm_checkpoint(rd: RunDir, arm: int, name: str, r: int) -> Path:
    """rsl-rl checkpoint of arm ``arm`` in round ``r`` (round 0: ``RUN_DIR/arms/<k>_<name>.pt``)."""
    return rd.arm_checkpoint(arm, name) if r == 0 else rd.arms / f"round{r}" / f"{arm}_{name}.pt"


def best_dir(rd: RunDir) -> Path:
    return rd.path / "best"


def manifest_entry(folder: Path, name: str) -> dict | None:
    """The ``candidates.json`` entry of ``name`` in a candidate folder (None if there is none)."""
    path = folder / "candidates.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text()).get(name)
    except (ValueError, AttributeError):
        return None


# -- triggers -----------------------------------------------------------------------------------------


def _finite(values: Sequence[float]) -> list[float]:
    """The finite entries of a curve, in order."""
    return [float(v) for v in values if v is not None and math.isfinite(v)]


def regret(curve: Sequence[float], best_curve: Sequence[float]) -> float:
    """R = sum_j (b_min(j, L) - cs_j) over the arm's finite per-iteration values (module docstring)."""
    cs, b = _finite(curve), _finite(best_curve)
    last = len(b) - 1
    return float(sum(b[min(j, last)] - u for j, u in enumerate(cs)))


def regret_trigger(curves: Sequence[Sequence[float]], best_curve: Sequence[float]) -> bool:
    """The paper's test: every live arm's regret against ``best_curve`` exceeds |ms| sqrt(n_i) and
    none beats ms = max(best_curve). ``curves``: each live arm's per-iteration task-metric values."""
    b = _finite(best_curve)
    if not b or not curves:
        return False
    ms = max(b)
    for curve in curves:
        cs = _finite(curve)
        if not cs or max(cs) > ms:
            return False
        if regret(cs, b) <= abs(ms) * math.sqrt(len(cs)):
            return False
    return True


def round_trigger(curves: Sequence[Sequence[float]], iterations: Sequence[float], quarantined: Sequence[bool],
                  n_iters: int, best_curve: Sequence[float] | None = None,
                  every_arm: bool = False) -> str | None:
    """Why the current candidate set is done ("n_iters", "regret", "all_quarantined"), or None.

    Per arm of the current set, in arm order: ``curves[k]`` its per-iteration task-metric values
    (``ArmStats.curve``'s values), ``iterations[k]`` its PPO iterations in full-batch units
    (``ArmStats.iterations``), ``quarantined[k]`` whether its reward was quarantined.
    ``best_curve``: the per-iteration curve of the best arm of the earlier rounds (None in round 0);
    ``every_arm``: "n_iters" needs every live arm at n_iters, not just one (the naive selector).
    """
    if not (len(curves) == len(iterations) == len(quarantined)):
        raise ValueError("curves, iterations and quarantined need one entry per arm")
    live = [k for k, q in enumerate(quarantined) if not q]
    if not live:
        return "all_quarantined"
    done = [iterations[k] >= n_iters for k in (live if every_arm else range(len(curves)))]
    if all(done) if every_arm else any(done):
        return "n_iters"
    if best_curve and regret_trigger([curves[k] for k in live], best_curve):
        return "regret"
    return None


# -- building a set -------------------------------------------------------------------------------------


@dataclass
class NewSet:
    """A generated candidate set before it replaces the arms."""

    candidates: list[Candidate]
    """Valid candidates, scratch ones first (at most K)."""
    roles: dict[str, str] = field(default_factory=dict)
    """name -> "scratch" or "around_best"."""
    rejected: dict[str, str] = field(default_factory=dict)
    """name -> reason, for every sample that did not pass validation."""
    codes: dict[str, str] = field(default_factory=dict)
    """Code of every sample (valid or not)."""
    validation: dict = field(default_factory=dict)
    """name -> sandbox.ValidationResult."""
    note: str | None = None


def _split(k: int) -> tuple[int, int]:
    """(from scratch, conditioned on the best): k // 2 and the rest."""
    return k // 2, k - k // 2


def build_parametric_set(
    task, k: int, seed: int, best: Candidate | None, validate: Callable, name_offset: int = 0
) -> NewSet:
    """``sample(k // 2)`` + ``resample_around([best], k - k // 2)``; all k from scratch when the best
    candidate is not parametric (its parameters are unknown)."""
    from orso_warp.generate.parametric import ParametricGenerator

    gen = ParametricGenerator(task, seed)
    gen.count = name_offset
    n_scratch, n_best = _split(k)
    note = None
    if best is None or best.origin != "parametric" or not best.params:
        note = (f"best candidate {best.name if best else None!r} is not parametric: "
                f"all {k} candidates sampled from scratch")
        n_scratch, n_best = k, 0
    scratch = gen.sample(n_scratch)
    around = gen.resample_around([best], n_best) if n_best else []
    cands = scratch + around
    roles = {c.name: "scratch" for c in scratch} | {c.name: "around_best" for c in around}
    codes = {c.name: c.code for c in cands}
    results = validate(codes)
    rejected = {n: r.reason for n, r in results.items() if not r.ok}
    rejected |= {n: "validator returned no result" for n in codes if n not in results}
    valid = [c for c in cands if c.name not in rejected]
    return NewSet(valid, roles, rejected, codes, results, note)


def build_llm_set(gen, k: int, best_code: str | None, feedback: str) -> NewSet:
    """``generate(k // 2)`` + ``generate(k - k // 2, feedback, base_code)`` on an ``LLMGenerator``
    (which validates through the injected validator); all k from scratch when there is no best code.
    Raises ``LLMError`` when the endpoint fails."""
    n_scratch, n_best = _split(k) if best_code is not None else (k, 0)
    out = NewSet([])
    for n, kwargs, role in ((n_scratch, {}, "scratch"),
                            (n_best, {"feedback": feedback, "base_code": best_code}, "around_best")):
        if n == 0:
            continue
        result = gen.generate(n, **kwargs)
        out.candidates += result.candidates
        out.roles |= {c.name: role for c in result.candidates}
        out.validation |= result.validation
        for rej in result.rejected:
            out.rejected[rej.name] = rej.reason
            if rej.code is not None:
                out.codes[rej.name] = rej.code
        out.codes |= {c.name: c.code for c in result.candidates}
    return out


def write_round(folder: Path, new: NewSet, num_arms: int, parent: dict | None) -> None:
    """The round's candidate folder; ``validation.json`` (what ``--resume`` reads) is written last."""
    if folder.exists():  # a set left half-written by a kill during the same round's generation
        shutil.rmtree(folder)
    write_candidate_set(new.candidates, folder, new.validation, overwrite=True)
    manifest_path = folder / "candidates.json"
    manifest = json.loads(manifest_path.read_text())
    for name, entry in manifest.items():
        entry["role"] = new.roles.get(name)
        if entry["role"] == "around_best" and parent is not None:
            entry["parent"] = {"name": parent["name"], "round": parent["round"]}
    manifest_path.write_text(json.dumps(manifest, indent=2, default=str) + "\n")
    if new.rejected:
        (folder / "rejected").mkdir(exist_ok=True)
        for name in new.rejected:
            if name in new.codes:
                (folder / "rejected" / f"{name}.py").write_text(new.codes[name])
    atomic_write_json(folder / "validation.json", {
        "valid": [c.name for c in new.candidates],
        "rejected": new.rejected,
        "num_arms": num_arms,
        "note": new.note,
    })


# -- the run's rounds ------------------------------------------------------------------------------------


class Rounds:
    """The run's candidate sets over time: when a new one is due, generating it, and the best so far.

    Methods take the run (``orso.Orso``) for what they read: config, task, run folder, arms, selector,
    history, and the bank (to save the best arm's checkpoint before its arm is replaced).
    """

    def __init__(self, start_round: int = 0):
        self.round = start_round
        """Index of the current candidate set (0: the set the run started with)."""
        self.generation_attempts = start_round
        """New sets tried so far, failed ones included (at most rounds - 1)."""
        self.prev_best: dict | None = None
        """Best arm of the earlier rounds (see ``best_overall``); None in round 0."""
        self.events: list[dict] = []
        """One entry per generation attempt: trigger, outcome, new candidates or the error."""
        self.pending_events: list[dict] = []
        """Attempts made since the last history row (the next row carries them)."""

    def due(self, run) -> str | None:
        """Why a new candidate set should start now, or None (no generator, no rounds or budget left)."""
        cfg = run.cfg
        if cfg.generator == "none" or self.generation_attempts >= cfg.rounds - 1:
            return None
        if run.total_env_steps >= run.budget_env_steps:
            return None
        arms = run.arms.stats
        return round_trigger([[v for _, v in a.curve] for a in arms], [a.iterations for a in arms],
                             [a.quarantined is not None for a in arms], n_iters=cfg.n_iters,
                             best_curve=self.prev_best["curve"] if self.prev_best else None,
                             every_arm=cfg.selector == "naive")

    def new_set(self, run, reason: str) -> list | None:
        """Generate round r + 1's candidates; None (and the current set stays) when generation fails.

        Every attempt uses one of the rounds - 1 regenerations and is recorded in ``events``, so a
        resumed run neither repeats it nor loses it.
        """
        from orso_warp.arm_set import pad
        from orso_warp.candidates import CandidateError, candidate_from_code

        r = self.round + 1
        self.generation_attempts += 1
        best = self.best_overall(run)  # None: every arm so far was quarantined, the new set starts from scratch
        event = {"round": r, "step": run.step_index, "env_steps": run.total_env_steps, "trigger": reason,
                 "generator": run.cfg.generator,
                 "best": best and {"name": best["name"], "round": best["round"], "estimate": best["estimate"]}}
        log.info("round %d: trigger %s at step %d; generating %d %s candidates (best so far: %s)", r, reason,
                 run.step_index, run.K, run.cfg.generator, best and f"{best['name']}, round {best['round']}")
        t0 = time.perf_counter()
        try:
            new = self._generate(run, r, best)
            if not new.candidates:
                lines = "; ".join(f"{n}: {why}" for n, why in new.rejected.items()) or "no samples"
                raise CandidateError(f"no valid candidate among {len(new.codes)} generated ({lines})")
        except Exception as e:  # an LLM outage or a bad set must not end a long run: keep the current set
            event |= {"status": "failed", "error": f"{type(e).__name__}: {e}", "seconds": time.perf_counter() - t0}
            log.exception("round %d: candidate generation failed (%s: %s); continuing with the current set "
                          "(round %d)", r, type(e).__name__, e, self.round)  # the traceback goes to run.log
            self._record(event)
            return None
        if best is not None and best["round"] == self.round:  # the best so far is about to be replaced
            self.save_best(run, best)
        self.prev_best = best
        folder = candidates_dir(run.rd, r)
        write_round(folder, new, run.K, best)
        valid = [candidate_from_code(c.code, c.name, str(folder / f"{c.name}.py")) for c in new.candidates]
        event |= {"status": "ok", "seconds": time.perf_counter() - t0,
                  "candidates": [c.name for c in new.candidates],
                  "roles": {c.name: new.roles.get(c.name) for c in new.candidates},
                  "rejected": new.rejected, "note": new.note}
        log.info("round %d: %d candidates (%s), %d rejected", r, len(new.candidates),
                 ", ".join(c.name for c in new.candidates), len(new.rejected))
        self.round = r
        self._record(event)
        return pad(valid, run.K)

    def _record(self, event: dict) -> None:
        self.events.append(event)
        self.pending_events.append(event)

    def _generate(self, run, r: int, best: dict) -> NewSet:
        from orso_warp.arm_set import validation_args
        from orso_warp.candidates import validator_for

        cfg = run.cfg
        args = validation_args(cfg, run.rd)
        validate = validator_for(run.task, args.pop("workdir"), **args)
        if cfg.generator == "parametric":
            parent = None
            if best is not None and best.get("params"):
                parent = Candidate(best["name"], best["code"], dict(best["params"]), "parametric")
            offset = r * 10 ** max(2, len(str(run.K - 1)))  # unique names across rounds: cartpole_p100, ...
            return build_parametric_set(run.task, run.K, cfg.seed + 1000 * r, parent, validate, offset)
        from orso_warp.generate.llm import LLMGenerator, feedback_for

        gen = LLMGenerator(run.task, cfg.llm, run.rd.path / "llm_log", validate)
        if best is None:
            return build_llm_set(gen, run.K, None, "")
        return build_llm_set(gen, run.K, best["code"], feedback_for(best, run.log.history))

    def current_best(self, run) -> dict | None:
        """The current set's best arm by the run's best-arm rule (``Orso.best_arms``) as a best-so-far
        record, ``estimate`` its score by that rule; None when every arm of the set was quarantined."""
        rules = run.best_arms() if any(not a.quarantined for a in run.arms.stats) else {}
        picked = next((rules[r] for r in (run.best_rule, "paper", "mean") if rules.get(r)), None)
        live = [k for k, a in enumerate(run.arms.stats) if not a.quarantined]
        if not live:
            return None
        k, score = (picked["arm"], picked["score"]) if picked else (live[0], -math.inf)
        st = run.arms.stats[k]
        curve = [v for _, v in st.curve]
        entry = manifest_entry(candidates_dir(run.rd, self.round), st.name)
        params = dict(entry["params"]) if entry and entry.get("origin") == "parametric" and entry.get("params") else None
        return {
            "round": self.round, "arm": k, "name": st.name, "code": run.arms.candidates[k].code,
            "estimate": score if score is not None and math.isfinite(score) else -math.inf,
            "last_utility": st.last_utility, "score_max": max(curve) if curve else None,
            "utilities": list(st.utilities), "curve": curve, "params": params,
            "env_steps": st.env_steps, "checkpoint": None, "rules": rules,
        }  # fmt: skip

    def best_overall(self, run) -> dict | None:
        """Best arm over every round so far: the current set's best unless an earlier round's best
        has a higher selector estimate (ties keep the earlier one); None if there is none."""
        cur = self.current_best(run)
        if cur is None or (self.prev_best is not None and cur["estimate"] <= self.prev_best["estimate"]):
            return self.prev_best
        return cur

    def save_best(self, run, best: dict) -> None:
        """Copy a live arm's checkpoint and code to RUN_DIR/best/ (the record then points there)."""
        folder = best_dir(run.rd)
        folder.mkdir(exist_ok=True)
        tag = f"round{best['round']}_{best['arm']}_{best['name']}"
        checkpoint.save(folder / f"{tag}.pt", run.arm_checkpoint(best["arm"]))
        (folder / f"{tag}.py").write_text(best["code"])
        best["checkpoint"] = f"best/{tag}.pt"
        info = {k: v for k, v in best.items() if k not in ("utilities", "curve", "rules")}
        atomic_write_json(folder / "best.json", json_safe(info))

    def state_dict(self) -> dict:
        return {"round": self.round, "generation_attempts": self.generation_attempts, "prev_best": self.prev_best,
                "round_events": self.events, "pending_events": self.pending_events}

    def load_state_dict(self, state: dict) -> None:
        self.round = state["round"]
        self.generation_attempts = state["generation_attempts"]
        self.prev_best = state["prev_best"]
        self.events = list(state["round_events"])
        self.pending_events = list(state["pending_events"])


__all__ = [
    "NewSet", "Rounds", "arm_checkpoint", "best_dir", "build_llm_set", "build_parametric_set", "candidates_dir",
    "manifest_entry", "regret", "regret_trigger", "round_trigger",
    "write_round",
]
