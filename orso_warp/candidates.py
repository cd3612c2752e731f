"""Reward candidates: load them, validate them by rejection sampling, guard them during training.

A candidate is Python source defining ``compute_reward(state) -> (reward (n,), {component: (n,)})``
over the task's documented reward state. Every candidate, shipped or generated, goes through the
same path: the sandbox's AST allow-list and restricted namespace (``sandbox.compile_reward``),
then validation on a short random-action rollout in a separate, resource-limited process
(``sandbox.validate_rewards``), then, in the run, a ``GuardedReward`` that isolates a candidate
that starts failing (exception, NaN/Inf) so the other arms go on.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import torch

from orso_warp import sandbox
from orso_warp.cuda_graphs import is_capture_failure
from orso_warp.task import RewardFn, Task


class CandidateError(ValueError):
    """No usable candidates, or a candidate file that cannot be read."""


@dataclass
class RewardCandidate:
    name: str
    code: str
    fn: RewardFn
    source: str = "<string>"
    """File the code came from, or a note such as "generated"."""


def candidate_from_code(code: str, name: str, source: str = "<string>") -> RewardCandidate:
    """Compile candidate source through the sandbox (raises sandbox.UnsafeCodeError)."""
    return RewardCandidate(name=name, code=code, fn=sandbox.compile_reward(code, name), source=source)


def load_candidate_file(path: str | Path) -> RewardCandidate:
    path = Path(path)
    if not path.is_file():
        raise CandidateError(f"reward candidate file not found: {path}")
    return candidate_from_code(path.read_text(), path.stem, str(path))


def candidate_files(directory: str | Path) -> list[Path]:
    """The ``*.py`` files of a candidate folder (names starting with "_" are skipped), sorted."""
    directory = Path(directory)
    if not directory.is_dir():
        raise CandidateError(f"candidate folder not found: {directory}")
    files = sorted(p for p in directory.glob("*.py") if not p.name.startswith("_"))
    if not files:
        raise CandidateError(f"no reward candidates (*.py) in {directory}")
    return files


def metric_candidate_code(task: Task) -> str:
    """The "no design" baseline: train on the task metric's per-step value itself."""
    return (
        f'"""No reward design: the task metric itself ({task.metric_doc})."""\n'
        "import torch\n\n\n"
        "def compute_reward(state):\n"
        '    return state["task_metric"], {"task_metric": state["task_metric"]}\n'
    )


# -- validation by rejection sampling ---------------------------------------------------------------
def record_reward_states(
    task: Task, num_envs: int = 16, steps: int = 50, seed: int = 0, device: str | None = None
) -> list[dict[str, torch.Tensor]]:
    """Reward states (CPU tensors, for the sandbox process) of a short uniform-random-action rollout on a
    small batch. ``device``: the run's default (CUDA when present), so the run's compiled kernels serve."""
    from orso_warp.env import EnvConfig, OrsoEnv

    # Eager: a short rollout, which capturing its step would slow down rather than speed up.
    env = OrsoEnv(task, EnvConfig(num_envs=num_envs, device=device, seed=seed, capture_env_step=False))
    gen = torch.Generator(device=env.device).manual_seed(seed)
    states = []
    for _ in range(steps):
        actions = torch.rand(num_envs, env.num_actions, device=env.device, generator=gen) * 2 - 1
        env.step(actions)
        states.append({k: v.detach().cpu().clone() for k, v in env.reward_state.items()})
    return states


@dataclass
class ValidationReport:
    valid: list[RewardCandidate]
    rejected: dict[str, str] = field(default_factory=dict)
    """Candidate name -> reason."""
    results: dict[str, sandbox.ValidationResult] = field(default_factory=dict)


def validate_candidates(
    codes: dict[str, str],
    task: Task,
    workdir: Path | None = None,
    num_envs: int = 16,
    steps: int = 50,
    timeout_s: float = 60.0,
    memory_mb: int = 4096,
    states: list[dict[str, torch.Tensor]] | None = None,
) -> ValidationReport:
    """Run each candidate on a random-action rollout in a sandbox process; keep those that pass."""
    workdir = Path(workdir).resolve() if workdir is not None else Path(tempfile.mkdtemp(prefix="orso-validate-"))
    workdir.mkdir(parents=True, exist_ok=True)
    states_path = workdir / "reward_states.pt"
    if not states_path.exists() or states is not None:
        torch.save(states if states is not None else record_reward_states(task, num_envs, steps), states_path)
    results = sandbox.validate_rewards(codes, states_path, timeout_s=timeout_s, memory_mb=memory_mb, workdir=workdir)
    report = ValidationReport(valid=[], results=results)
    for name, res in results.items():
        if res.ok:
            report.valid.append(candidate_from_code(codes[name], name))
        else:
            report.rejected[name] = res.reason
    return report


def validator_for(task: Task, workdir: Path, **kwargs):
    """A ``validate(codes) -> {name: ValidationResult}`` callable for the generators."""
    def validate(codes: dict[str, str]) -> dict[str, sandbox.ValidationResult]:
        return validate_candidates(codes, task, workdir, **kwargs).results

    return validate


# -- in-run guard -----------------------------------------------------------------------------------
class GuardedReward:
    """Wraps one arm's candidate in the training loop.

    An exception is caught (reward 0 for that call) and remembered; non-finite values are zeroed
    so PPO is not poisoned, and flagged on the device. ``failure()`` (one host sync, called once
    per PPO iteration) tells whether the arm must be quarantined. Component means are accumulated
    on the device for logging. Every per-call update is an in-place device op, so a call can be
    captured in the env's CUDA graph and replayed.
    """

    def __init__(self, candidate: RewardCandidate, device: torch.device):
        self.candidate = candidate
        self.name = candidate.name
        self.device = device
        self.error: str | None = None
        self.checked = False
        """The first call's full output check (it syncs) has passed."""
        self.nonfinite = torch.zeros((), dtype=torch.bool, device=device)
        self.component_sums: dict[str, torch.Tensor] = {}
        self.reward_sum = torch.zeros((), device=device)
        self.call_count = torch.zeros((), device=device)
        """Calls since the last ``pop_component_means`` (on the device: replays count too)."""

    def __call__(self, state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        n = state["actions"].shape[0]
        if self.error is not None:
            return torch.zeros(n, device=self.device), {}
        # Version counters of the state's persistent tensors (views of the simulator's arrays and task
        # buffers): read on the host, no sync. Validation rejects in-place writes on recorded states;
        # this catches one that only happens mid-training (inference-mode temporaries have no counter).
        versions = [(k, v, v._version) for k, v in state.items() if isinstance(v, torch.Tensor) and not v.is_inference()]
        try:
            reward, comps = self.candidate.fn(state)
            written = [k for k, v, ver in versions if v._version != ver]
            if written:
                raise ValueError(f"modified state['{written[0]}'] in place (reward code must not write to its "
                                 "inputs; the worlds of this step may carry the write)")
            if not self.checked:  # full check (types, shapes, device, finiteness) once; it syncs
                problem = sandbox.check_step_output(reward, comps, n, self.device)
                if problem is not None:
                    raise ValueError(problem)
                self.checked = True
            elif reward.shape != (n,):  # later calls: the cheap host-side part only
                raise ValueError(f"reward has shape {tuple(reward.shape)}, expected ({n},)")
        except Exception as e:  # an untrusted reward may raise anything: isolate it, report it
            if is_capture_failure(e):  # e.g. a host sync, which a CUDA graph cannot hold: the env runs eagerly
                raise
            self.error = f"{type(e).__name__}: {e}"
            return torch.zeros(n, device=self.device), {}
        self.nonfinite |= ~torch.isfinite(reward).all()
        reward = torch.nan_to_num(reward.float(), nan=0.0, posinf=0.0, neginf=0.0)
        self.reward_sum += reward.mean()
        for k, v in comps.items():
            self.nonfinite |= ~torch.isfinite(v).all()
            mean = torch.nan_to_num(v.float().mean(), nan=0.0)
            if k not in self.component_sums:  # first seen: an eager call (each layout runs eagerly before capture)
                with torch.inference_mode(False):  # a normal tensor: updated in place in and out of inference mode
                    self.component_sums[k] = torch.zeros((), device=self.device)
            self.component_sums[k] += mean
        self.call_count += 1
        return reward, comps

    def failure(self) -> str | None:
        """Why this reward must be quarantined, or None. Syncs once."""
        if self.error is not None:
            return self.error
        if bool(self.nonfinite):
            return "returned NaN or Inf"
        return None

    def pop_component_means(self) -> dict[str, float]:
        """Mean of each component (and the total) since the last call; one transfer. Zeroes the sums in place."""
        names = ["reward", *self.component_sums]
        sums = [self.reward_sum, *self.component_sums.values()]
        count, *vals = torch.stack([self.call_count, *sums]).tolist()
        for t in (self.call_count, *sums):
            t.zero_()
        return {} if count == 0 else {k: v / count for k, v in zip(names, vals)}
