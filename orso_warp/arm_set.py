"""The arms of a run: one reward candidate each, its in-run guard, and what the loop knows about it.

One loader serves every candidate set: round 0 reads the user's folder (or a baseline), validates
every candidate by rejection sampling and copies the valid ones into the run folder; a resumed run and
later rounds re-read the run folder's own copies. A set with fewer valid candidates than arms is
padded with placeholder arms that are retired at once (``UNUSED``).
"""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from orso_warp import distributed, rounds
from orso_warp.candidates import (
    CandidateError,
    GuardedReward,
    RewardCandidate,
    candidate_files,
    candidate_from_code,
    metric_candidate_code,
    validate_candidates,
    validation_batch_sizes,
)
from orso_warp.config import OrsoConfig
from orso_warp.run_dir import RunDir, atomic_write_json
from orso_warp.task import Task
from orso_warp.utility import MetricWindow

log = logging.getLogger(__name__)

UNUSED = "no candidate"
"""``RewardCandidate.source`` of a placeholder arm (its set had fewer valid candidates than arms)."""


@dataclass
class ArmStats:
    """What the loop knows about one arm (host side, a few numbers per iteration)."""

    name: str
    env_steps: int = 0
    iterations: float = 0.0
    """PPO iterations in units of full-batch iterations (a split-mode arm on 1/8 of the slots adds 1/8)."""
    pulls: int = 0
    quarantined: str | None = None
    curve: list[tuple[int, float]] = field(default_factory=list)
    """(total env steps of the run, cs) after every iteration the arm had slots."""
    last_utility: float = float("nan")
    utilities: list[float] = field(default_factory=list)
    """Finite utility (wacs) of every selection step the arm took part in: its learning curve for the
    regret trigger (rounds.py)."""
    unstable: int = 0
    """World resets of this arm's slots because the simulation diverged (not the reward's fault)."""
    window: MetricWindow | None = None
    """The arm's cs_j (utility.py)."""

    def state_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if k != "window"} | {"window": self.window.state_dict()}

    @staticmethod
    def from_state_dict(d: dict, make_window: Callable[[], MetricWindow]) -> ArmStats:
        d = dict(d)
        window = make_window()
        window.load_state_dict(d.pop("window"))
        return ArmStats(**{**d, "curve": [tuple(c) for c in d["curve"]]}, window=window)


class ArmSet:
    """K arms: ``candidates[k]``, ``guards[k]`` (the reward the env calls) and ``stats[k]``."""

    def __init__(self, candidates: list[RewardCandidate], device: torch.device, make_window: Callable[[], MetricWindow],
                 round_index: int, compile_rewards: bool = False):
        self.candidates = candidates
        self.guards = [GuardedReward(c, device, compile=compile_rewards) for c in candidates]
        self.stats = [ArmStats(c.name, window=make_window()) for c in candidates]
        self.make_window = make_window
        for k, c in enumerate(candidates):
            if c.source == UNUSED:
                self.stats[k].quarantined = f"no valid candidate for this arm in round {round_index}"

    def __len__(self) -> int:
        return len(self.candidates)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.candidates]

    def unused(self) -> list[int]:
        """Placeholder arms (retired from the start)."""
        return [k for k, c in enumerate(self.candidates) if c.source == UNUSED]

    def all_quarantined(self) -> bool:
        return all(s.quarantined for s in self.stats)

    def quarantine_failures(self, active: list[int]) -> list[int]:
        """Quarantine every active arm whose reward started failing (each guard's copy from ``start_read``, or
        one host sync per arm); returns them."""
        newly = []
        # Under torchrun a reward failing on one rank's worlds quarantines its arm on every rank.
        failures = distributed.all_gather_object([self.guards[k].failure() for k in active])
        for i, k in enumerate(active):
            failure = next((f[i] for f in failures if f[i]), None)
            if failure and not self.stats[k].quarantined:
                self.stats[k].quarantined = failure
                log.error("arm %d (%s) quarantined: %s", k, self.stats[k].name, failure)
                newly.append(k)
        return newly

    def state_dict(self) -> dict:
        return {"stats": [s.state_dict() for s in self.stats], "guard_errors": [g.error for g in self.guards]}

    def load_state_dict(self, state: dict) -> None:
        self.stats = [ArmStats.from_state_dict(d, self.make_window) for d in state["stats"]]
        for g, err in zip(self.guards, state["guard_errors"]):
            g.error = err


# -- loading a candidate set ------------------------------------------------------------------------------
def pad(cands: list[RewardCandidate], num_arms: int) -> list[RewardCandidate]:
    """A new set with fewer valid candidates than arms: the extra arms hold a placeholder and are retired."""
    def zero(state):
        return torch.zeros(state["actions"].shape[0], device=state["actions"].device), {}

    return cands + [RewardCandidate(f"unused{k}", "", zero, UNUSED) for k in range(len(cands), num_arms)]


def validation_args(cfg: OrsoConfig, rd: RunDir) -> dict:
    """How a run validates a candidate set: at the batch sizes and on the device it will train with, so
    validation calls a reward exactly as training will (``candidates.validate_candidates``)."""
    return {"workdir": rd.path / "validation", "num_envs": cfg.validation_envs, "steps": cfg.validation_steps,
            "device": cfg.device, "batch_sizes": validation_batch_sizes(cfg.num_envs, cfg.mode, cfg.num_blocks)}


def first_set_codes(cfg: OrsoConfig, task: Task) -> dict[str, str]:
    """A new run's round-0 candidates, name -> code (a missing or empty folder raises: read before the
    run folder is claimed, so that such a mistake leaves no folder behind)."""
    if cfg.baseline == "human":
        return {"human": task.human_reward.read_text()}
    if cfg.baseline == "metric":
        return {"task_metric": metric_candidate_code(task)}
    folder = first_set_folder(cfg, task)
    return {p.stem: p.read_text() for p in candidate_files(folder)}


def first_set_folder(cfg: OrsoConfig, task: Task) -> Path:
    folder = Path(cfg.candidates) if cfg.candidates else task.candidates_dir
    if folder is None:
        raise CandidateError(f"task {task.name!r} ships no candidate set; pass --candidates DIR")
    return folder


def load_first_set(cfg: OrsoConfig, task: Task, rd: RunDir, resuming: bool,
                   codes: dict[str, str] | None = None) -> list[RewardCandidate]:
    """Round 0: read the candidate set (``codes``: a new run's, read already), validate every candidate
    by rejection sampling, keep the valid ones (a new run copies them and every rejection's reason into
    the run folder)."""
    if resuming:  # the run's own copies: the same code as when it started
        files = candidate_files(rd.candidates)
        order = json.loads((rd.candidates / "validation.json").read_text())["valid"]
        codes = {p.stem: p.read_text() for p in files}
        codes = {name: codes[name] for name in order}
    else:
        codes = codes if codes is not None else first_set_codes(cfg, task)
        if cfg.baseline not in ("human", "metric"):
            manifest = first_set_folder(cfg, task) / "candidates.json"
            if manifest.is_file():  # generator manifest: params for rounds
                shutil.copyfile(manifest, rd.candidates / "candidates.json")
    report = validate_candidates(codes, task, **validation_args(cfg, rd))
    if not resuming:
        for name, code in codes.items():
            sub = rd.candidates if name not in report.rejected else rd.candidates / "rejected"
            sub.mkdir(exist_ok=True)
            (sub / f"{name}.py").write_text(code)
        atomic_write_json(rd.candidates / "validation.json",
                          {"valid": [c.name for c in report.valid], "rejected": report.rejected})
    for name, reason in report.rejected.items():
        log.warning("candidate %s rejected: %s", name, reason)
    if not report.valid:
        lines = "\n".join(f"  {n}: {r}" for n, r in report.rejected.items())
        raise CandidateError(f"no valid reward candidate among {len(codes)}:\n{lines}")
    return report.valid


def load_round(rd: RunDir, r: int) -> list[RewardCandidate]:
    """Round r > 0 (a resume inside it, or right after its generation): its set, from its folder."""
    folder = rounds.candidates_dir(rd, r)
    info = json.loads((folder / "validation.json").read_text())
    cands = [candidate_from_code((folder / f"{n}.py").read_text(), n, str(folder / f"{n}.py")) for n in info["valid"]]
    return pad(cands, int(info["num_arms"]))


def shared_set(load: Callable[[], list[RewardCandidate]]) -> list[RewardCandidate]:
    """``load()`` (which reads, validates and copies into the run folder) on rank 0 alone; the other
    ranks of a torchrun run compile the same code (``distributed.py``). Placeholders come last (``pad``)."""
    if not distributed.is_distributed():
        return load()

    def specs() -> list[tuple]:
        cands = load()
        return [(c.code, c.name, c.source, c.component_names) for c in cands if c.source != UNUSED] + [len(cands)]

    *real, num_arms = distributed.from_rank0(specs)
    return pad([candidate_from_code(*spec) for spec in real], num_arms)


__all__ = ["UNUSED", "ArmSet", "ArmStats", "load_first_set", "load_round", "pad", "shared_set", "validation_args"]
