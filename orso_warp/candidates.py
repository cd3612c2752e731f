"""Reward candidates: load them, validate them by rejection sampling, guard them during training.

A candidate is Python source defining ``compute_reward(state) -> (reward (n,), {component: (n,)})``
over the task's documented reward state. Every candidate, shipped or generated, goes through the
same path: the sandbox's AST allow-list and restricted namespace (``sandbox.compile_reward``), then
validation on a short random-action rollout at the run's batch sizes in a separate, resource-limited
process (``sandbox.validate_rewards``) and, on a CUDA run, an in-process trial on the run's device
through the guard itself; then, wherever it is called (training, recording, gymnasium), a
``GuardedReward``: private copies of its state, limits, the output contract on every call, and a
candidate that starts failing is isolated so the other arms go on (see ``orso_warp/sandbox``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from orso_warp import sandbox
from orso_warp.compiled import CompiledWithFallback
from orso_warp.cuda_graphs import is_capture_failure
from orso_warp.host_copy import HostCopy
from orso_warp.task import RewardFn, Task

log = logging.getLogger(__name__)


class CandidateError(ValueError):
    """No usable candidates, or a candidate file that cannot be read."""


@dataclass
class RewardCandidate:
    name: str
    code: str
    fn: RewardFn
    source: str = "<string>"
    """File the code came from, or a note such as "generated"."""
    component_names: list[str] | None = None
    """Component keys fixed by validation (the guard holds every call to them); None: the first call's."""


def candidate_from_code(
    code: str, name: str, source: str = "<string>", component_names: list[str] | None = None
) -> RewardCandidate:
    """Compile candidate source through the sandbox (raises sandbox.UnsafeCodeError)."""
    return RewardCandidate(name, code, sandbox.compile_reward(code, name), source, component_names)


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


def reward_slots(reward, task: Task, num_envs: int, device: torch.device) -> list:
    """``make_env(reward=...)``'s rewards as env ``RewardSlot``s. A candidate file, ``"human"`` (the task's
    human reward) or a ``RewardCandidate`` is compiled through the sandbox and called through a
    ``GuardedReward``, as in training; a function is the caller's own code and is called as it is. A
    candidate set (a folder, or a list of any of these) gives each candidate one contiguous block of the
    worlds, in order (block sizes differ by at most one)."""
    from orso_warp.env import RewardSlot

    fns = _reward_fns(reward, task, torch.device(device))
    if len(fns) > num_envs:
        raise ValueError(f"{len(fns)} rewards for {num_envs} worlds: each reward needs a world at least")
    bounds = [i * num_envs // len(fns) for i in range(len(fns) + 1)]
    return [RewardSlot(slice(lo, hi), fn, name) for (name, fn), lo, hi in zip(fns, bounds, bounds[1:])]


def _reward_fns(reward, task: Task, device: torch.device) -> list[tuple[str, RewardFn]]:
    """(name, function) of each reward ``reward`` names (see ``reward_slots``)."""
    if isinstance(reward, (list, tuple)):
        return [fn for r in reward for fn in _reward_fns(r, task, device)]
    if isinstance(reward, RewardCandidate):
        return [(reward.name, GuardedReward(reward, device))]
    if callable(reward):
        return [(getattr(reward, "__name__", "reward"), reward)]
    path = task.human_reward if reward == "human" else Path(reward)
    files = candidate_files(path) if path.is_dir() else [path]
    return [fn for f in files for fn in _reward_fns(load_candidate_file(f), task, device)]


# -- validation by rejection sampling ---------------------------------------------------------------
def validation_batch_sizes(num_envs: int, mode: str = "single", num_blocks: int = 1) -> list[int]:
    """The batch sizes a run calls its rewards with: every slot in ``single`` mode; in ``split`` mode any
    number of its equal blocks (an arm may hold 1..num_blocks of them)."""
    if mode != "split" or num_blocks <= 1:
        return [num_envs]
    block = num_envs // num_blocks
    return [block * k for k in range(1, num_blocks + 1)]


def record_reward_states(
    task: Task, num_envs: int = 16, steps: int = 50, seed: int = 0, device: str | None = None,
    batch_sizes: list[int] | None = None,
) -> list[dict[str, torch.Tensor]]:  # fmt: skip
    """Reward states (CPU tensors, for the sandbox process) of a short uniform-random-action rollout.

    ``batch_sizes``: step i's state holds the first ``batch_sizes[i % len]`` worlds (constants whole),
    so validation sees every batch shape the run uses; the rollout has ``max(batch_sizes)`` worlds
    (default: ``[num_envs]``). ``device``: the run's default (CUDA when present), so the run's compiled
    kernels serve.
    """
    from orso_warp.env import EnvConfig, OrsoEnv

    sizes = batch_sizes or [num_envs]
    # Eager: a short rollout, which capturing its step would slow down rather than speed up.
    env = OrsoEnv(task, EnvConfig(num_envs=max(sizes), device=device, seed=seed, capture_env_step=False,
                                  warn_without_reward=False))  # states only
    gen = torch.Generator(device=env.device).manual_seed(seed)
    constants = task.constant_state_names
    states = []
    for i in range(steps):
        actions = torch.rand(env.num_envs, env.num_actions, device=env.device, generator=gen) * 2 - 1
        env.step(actions)
        n = sizes[i % len(sizes)]
        states.append({k: (v if k in constants else v[:n]).detach().cpu().clone() for k, v in env.reward_state.items()})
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
    device: str | torch.device | None = None,
    batch_sizes: list[int] | None = None,
    limits: sandbox.CallLimits | None = None,
) -> ValidationReport:
    """Run each candidate on a random-action rollout in a sandbox process; keep those that pass.

    ``batch_sizes`` (``validation_batch_sizes``) and ``device`` should be the run's: on a CUDA device the
    survivors then also go through an in-process trial there, through the training guard (``limits``),
    so validation calls a reward exactly as training will. The method tables are checked before and after.
    """
    _require_intact("before validation")
    workdir = Path(workdir).resolve() if workdir is not None else Path(tempfile.mkdtemp(prefix="orso-validate-"))
    workdir.mkdir(parents=True, exist_ok=True)
    sizes = batch_sizes or [num_envs]
    key = hashlib.sha1(json.dumps([sizes, steps]).encode()).hexdigest()[:8]
    states_path = workdir / f"reward_states_{key}.pt"
    if not states_path.exists() or states is not None:
        if states is None:
            states = record_reward_states(task, num_envs, steps, device=None if device is None else str(device),
                                          batch_sizes=sizes)  # fmt: skip
        torch.save(states, states_path)
    results = sandbox.validate_rewards(codes, states_path, timeout_s=timeout_s, memory_mb=memory_mb, workdir=workdir)
    run_device = torch.device(device) if device is not None else _default_device()
    passed = [n for n, r in results.items() if r.ok]
    if run_device.type == "cuda" and passed:
        recorded = states if states is not None else torch.load(states_path, weights_only=True)
        for name in passed:
            cand = candidate_from_code(codes[name], name, component_names=results[name].component_names)
            results[name] = trial_reward(cand, recorded, run_device, limits, results[name])
    _require_intact("after validation")
    report = ValidationReport(valid=[], results=results)
    for name, res in results.items():
        if res.ok:
            report.valid.append(candidate_from_code(codes[name], name, component_names=res.component_names))
        else:
            report.rejected[name] = res.reason
    return report


def _default_device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def _require_intact(when: str) -> None:
    tampered, not_restored = sandbox.integrity.check_and_restore()
    if tampered:
        log.error("torch method tables changed %s: %s (%s)", when, ", ".join(tampered[:10]),
                  f"could not restore {not_restored}" if not_restored else "restored")  # fmt: skip
    if not_restored:
        raise sandbox.TamperError(f"{when}: could not restore {', '.join(not_restored[:10])}")


def trial_reward(
    cand: RewardCandidate, states: list[dict[str, torch.Tensor]], device: torch.device,
    limits: sandbox.CallLimits | None = None, passed: sandbox.ValidationResult | None = None,
) -> sandbox.ValidationResult:  # fmt: skip
    """Call ``cand`` through a ``GuardedReward`` on ``states`` moved to ``device``, in this process and
    under inference mode, exactly as training calls it; time each call with its kernels (a sync per call:
    validation only). Returns ``passed`` (the sandbox's result) with the call time and memory updated,
    or a rejection."""
    start = time.perf_counter()
    guard = GuardedReward(cand, device, limits)
    slowest, steps = 0.0, 0
    on_device = [{k: v.to(device) for k, v in s.items()} for s in states]
    with torch.inference_mode():
        for state in on_device:
            steps += 1
            _sync(device)
            t0 = time.perf_counter()
            guard(state, torch.zeros(state["actions"].shape[0], dtype=torch.bool, device=device))
            _sync(device)
            slowest = max(slowest, time.perf_counter() - t0)
            check_integrity([guard])
            if guard.error is not None:
                break
    failure = guard.failure()
    elapsed = time.perf_counter() - start
    if failure is not None:
        return sandbox.ValidationResult(False, f"on {device} (recorded step {steps - 1}): {failure}", elapsed_s=elapsed)
    base = passed or sandbox.ValidationResult(True, component_names=guard.names or [])
    return dataclasses.replace(base, elapsed_s=base.elapsed_s + elapsed, call_ms_max=1e3 * slowest,
                               retained_mb_max=guard.retained_mb_max)  # fmt: skip


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def validator_for(task: Task, workdir: Path, **kwargs):
    """A ``validate(codes) -> {name: ValidationResult}`` callable for the generators."""
    def validate(codes: dict[str, str]) -> dict[str, sandbox.ValidationResult]:
        return validate_candidates(codes, task, workdir, **kwargs).results

    return validate


# -- in-run guard -----------------------------------------------------------------------------------
class GuardedReward:
    """Wraps one arm's candidate wherever it is called: training, validation's trial, recording, gym.

    Each call runs through ``sandbox.call_reward`` (a private copy of the state, the call mode, the
    ``limits``, the method-table and in-place-write checks), then the output contract on the host (no
    sync): a floating (n,) tensor on the device, the component names fixed at validation, each (n,).
    Any failure is caught (reward 0 from then on) and remembered as a one-line reason. Non-finite values
    are zeroed so PPO is not poisoned, and flagged on the device, except in diverged worlds (the env
    passes their mask; their reward is zeroed too). ``failure()`` (once per PPO iteration: it reads the
    copy ``start_read`` enqueued, or syncs once) tells whether the arm must be quarantined. Component
    means are accumulated on the device. Every per-call update is an in-place device op, so a call can be captured in the env's
    CUDA graph and replayed.

    ``compile`` (``OrsoConfig.reward_compile``): after its first eager call the reward and the guard's work on
    its output are traced into one graph (``sandbox.trace_reward``) and compiled by TorchInductor, a few fused
    kernels where the eager call is one kernel per torch op (plus the private copy); at each batch size the
    graph runs only after it gave an eager call's numbers there (``_check_graph``). A reward that cannot be
    traced, or whose graph differs, runs eagerly (``compile_note`` says why); nothing else changes.
    """

    masks_unstable_worlds = True
    """The env calls ``guard(state, unstable)`` with the block's (n,) bool mask of diverged worlds."""

    def __init__(self, candidate: RewardCandidate, device: torch.device, limits: sandbox.CallLimits | None = None,
                 compile: bool = False):  # noqa: A002 - the config's word (OrsoConfig.reward_compile)
        self.candidate = candidate
        self.name = candidate.name
        self.device = torch.device(device)
        self.limits = limits or sandbox.CallLimits()
        self.names: list[str] | None = None if candidate.component_names is None else list(candidate.component_names)
        """Component names every call must return (in order): validation's, else the first call's."""
        self.error: str | None = None
        self.python_calls = 0
        """Calls that ran the reward's Python (eager calls and captures; a graph replay does not)."""
        self.checked_python_calls = 0
        """``python_calls`` at the last ``check_integrity``."""
        self.slowest_call_s = 0.0
        self.retained_mb_max = 0.0
        self.last_components: dict[str, torch.Tensor] = {}
        """The latest call's components, finite (zero where they were not), for recording."""
        self.nonfinite = torch.zeros((), dtype=torch.bool, device=self.device)
        self.sums: torch.Tensor | None = None
        """(1 + components,) sums of the per-call means: the total reward, then each component."""
        self.call_count = torch.zeros((), device=self.device)
        """Calls since the last ``pop_component_means`` (on the device: replays count too)."""
        if self.names is not None:
            self.sums = torch.zeros(1 + len(self.names), device=self.device)
        self._read = HostCopy()
        self._snapshot: list[float] | None = None
        """[call count, non-finite flag, sums...] copied by ``start_read``, until ``pop_component_means``."""
        self.compile = compile
        """Run the reward as a compiled graph where it can (``_check_graph``); else eagerly."""
        self.compile_note: str | None = None
        """Why the reward runs eagerly although ``compile`` asks otherwise (None: it does not, or not yet)."""
        self._graph: CompiledWithFallback | None = None
        self._graph_keys: list[str] = []
        """The state's keys the graph was traced with; its tensor inputs are those in ``_graph_inputs``."""
        self._graph_inputs: list[str] = []
        self._graph_fixed: dict[str, object] = {}
        """The state's non-tensor values at the trace (constants of the graph)."""
        self._graph_sizes: set[int] = set()
        """Batch sizes at which the graph equalled an eager call (only these run from the graph)."""

    def __call__(
        self, state: dict[str, torch.Tensor], unstable: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        n = state["actions"].shape[0]
        if self.error is None:
            try:
                return self._call(state, unstable, n)
            except Exception as e:  # an untrusted reward may raise anything: isolate it, report it
                if is_capture_failure(e):  # e.g. a host sync, which a CUDA graph cannot hold: the env runs eagerly
                    raise
                self.error = sandbox.short_reason(f"{type(e).__name__}: {e}")
        self.last_components = {}
        return torch.zeros(n, device=self.device), {}

    def _call(self, state, unstable: torch.Tensor | None, n: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        if self._graph is not None and unstable is not None and self._graph_fits(state, n):
            try:  # (the graph adds to the guard's sums in place, as _account does)
                return self._components(self._run_graph(state, unstable, self._accumulators()))
            except Exception as e:  # noqa: BLE001 - the compiled graph's failure is not the reward's: run it eagerly
                if is_capture_failure(e):
                    raise
                self._stay_eager(f"its compiled graph failed: {type(e).__name__}: {e}")
        self.python_calls += 1
        out, usage = sandbox.call_reward(self.candidate.fn, state, self.limits, self.device)
        self.slowest_call_s = max(self.slowest_call_s, usage.elapsed_s)
        self.retained_mb_max = max(self.retained_mb_max, usage.retained_mb, usage.grown_mb)
        problem = sandbox.return_problem(out, n, self.device, self.names)
        if problem is not None:
            raise ValueError(problem)
        reward, comps = out  # type: ignore[misc]
        if self.names is None:  # first call without validated names: this one's (checked above)
            self.names = list(comps)
            with torch.inference_mode(False):  # an ordinary tensor: updated in place in and out of inference mode
                self.sums = torch.zeros(1 + len(self.names), device=self.device)
        rows = self._rows(reward, comps, unstable)
        if self.compile and self.compile_note is None and unstable is not None and not _capturing(self.device):
            self._check_graph(state, unstable, n, rows)
        return self._account(*rows)

    def _rows(self, reward: torch.Tensor, comps: dict[str, torch.Tensor], unstable: torch.Tensor | None
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:  # fmt: skip
        """The guard's work on one output, eager or traced into the graph with the reward: the (1 + C, n) rows
        of reward and components, zero where not finite (and in diverged worlds), whether any was not finite,
        and each row's mean."""
        rows = torch.stack([reward.float(), *(v.float() for v in comps.values())])  # (1 + C, n)
        if unstable is not None:  # diverged worlds: not the reward's fault, and their reward is 0
            rows = torch.where(unstable, 0.0, rows)
        finite = torch.isfinite(rows)
        clean = torch.where(finite, rows, 0.0)
        return clean, ~finite.all(), clean.mean(dim=1)

    def _accumulators(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.nonfinite, self.sums, self.call_count  # type: ignore[return-value]

    @staticmethod
    def _static(tensors: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
        """The accumulators' sizes fixed for Dynamo (static sizes: no symbols, no guards on them)."""
        for t in tensors:
            torch._dynamo.mark_static(t)
        return tensors

    @staticmethod
    def _accumulate(accumulators: tuple[torch.Tensor, ...], nonfinite: torch.Tensor, means: torch.Tensor) -> None:
        """One call's flag and means into (non-finite flag, sums, call count), in place (eager, or traced into
        the graph, where these are its only writes)."""
        flag, sums, count = accumulators
        flag.bitwise_or_(nonfinite)
        sums.add_(means)
        count.add_(1)

    def _account(self, clean: torch.Tensor, nonfinite: torch.Tensor, means: torch.Tensor
                 ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:  # fmt: skip
        self._accumulate(self._accumulators(), nonfinite, means)
        return self._components(clean)

    def _components(self, clean: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        self.last_components = dict(zip(self.names, clean[1:].unbind(0)))  # type: ignore[arg-type]
        return clean[0], self.last_components

    # -- the compiled reward (``compile``) ----------------------------------------------------------
    def _check_graph(self, state: dict, unstable: torch.Tensor, n: int, eager: tuple[torch.Tensor, ...]) -> None:
        """Trace and compile the reward with ``_rows`` (once), and let it run from the graph at size ``n`` only
        if the graph gives this eager call's numbers (to float rounding; a sync, outside any capture: the env
        calls each new layout's rewards eagerly before capturing them). Else note why and stay eager."""
        try:
            if self._graph is None:
                self._trace(state, unstable)
            elif not self._traced_like(state):
                raise sandbox.NotTraceable("the reward state's keys or non-tensor values changed since the trace")
            # (this call is accounted already; tensors of the same kind as the guard's, or the next call recompiles)
            scratch = self._static(tuple(_zeros_of_the_same_kind(a) for a in self._accumulators()))
            clean = self._run_graph(state, unstable, scratch)
            if self._graph.error is not None:  # type: ignore[union-attr]
                raise sandbox.NotTraceable(f"compilation failed: {self._graph.error}")  # type: ignore[union-attr]
            differs = _graph_difference(eager, (clean, scratch[0].bool(), scratch[1]))
            if differs:
                raise sandbox.NotTraceable(f"its compiled graph differs from the eager call at {n} worlds: {differs}")
        except (sandbox.RewardTimeout, sandbox.RewardMemoryError, sandbox.TamperError):
            raise  # the reward's own Python broke its limits while traced: as in an eager call, its failure
        except Exception as e:  # noqa: BLE001 - tracing, compiling or comparing failed: not the reward's fault
            self._stay_eager(str(e) if isinstance(e, sandbox.NotTraceable) else f"{type(e).__name__}: {e}")
            return
        self._graph_sizes.add(n)

    def _run_graph(self, state: dict, unstable: torch.Tensor, accumulators: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """The compiled graph on the block's live views; its (1 + C, n) clean rows (it adds to ``accumulators``)."""
        return self._graph(*(state[k] for k in self._graph_inputs), unstable, *accumulators)  # type: ignore[misc]

    def _graph_fits(self, state: dict, n: int) -> bool:
        """Whether this call may run from the graph: a checked size and a state like the traced one (else the
        call goes down the eager path, whose check then finds the graph stale)."""
        return n in self._graph_sizes and self._traced_like(state)

    def _traced_like(self, state: dict) -> bool:
        """The traced keys, and the state's non-tensor values as traced (the graph holds them as constants)."""
        return list(state) == self._graph_keys and all(state[k] == v for k, v in self._graph_fixed.items())

    def _stay_eager(self, reason: str) -> None:
        self.compile_note, self._graph = sandbox.short_reason(reason), None
        log.warning("reward %s runs eagerly (not compiled): %s", self.name, self.compile_note)

    def _trace(self, state: dict, unstable: torch.Tensor) -> None:
        """The reward and ``_rows`` as one graph (``sandbox.trace_reward``: its Python under the limits once),
        compiled for every batch size; Inductor runs here, outside the reward's limits (trusted code)."""
        keys = list(state)
        inputs = [k for k, v in state.items() if isinstance(v, torch.Tensor)]
        fixed = {k: v for k, v in state.items() if not isinstance(v, torch.Tensor)}
        fn, names = self.candidate.fn, self.names

        def reward_and_guard(*args: torch.Tensor) -> torch.Tensor:
            *tensors, unstable_, flag, sums, count = args
            given = fixed | dict(zip(inputs, tensors))
            out = fn({k: given[k] for k in keys})
            if not (isinstance(out, tuple) and len(out) == 2 and isinstance(out[1], dict) and list(out[1]) == names):
                raise ValueError("the traced call's output is not the eager call's (reward, components)")
            clean, nonfinite, means = self._rows(out[0], out[1], unstable_)
            self._accumulate((flag, sums, count), nonfinite, means)
            return clean

        self.python_calls += 1
        example = [*(state[k] for k in inputs), unstable, *self._static(self._accumulators())]
        graph = sandbox.trace_reward(reward_and_guard, example, self.limits, self.device, writable=3)
        # (each guard's graph has its own forward code object, so Dynamo's per-function recompile limit is its own)
        self._graph = CompiledWithFallback(graph.forward, f"reward {self.name}", dynamic=True)
        self._graph_keys, self._graph_inputs, self._graph_fixed = keys, inputs, fixed

    def start_read(self) -> None:
        """Start the host copy that ``failure`` and ``pop_component_means`` read next (call count, non-finite
        flag, component sums as of now), and zero the sums after it: the loop reads them after launching the
        next rollout (``host_copy.py``)."""
        self._snapshot = None  # (a copy never read is replaced)
        parts = [self.call_count.view(1), self.nonfinite.view(1).float()]
        self._read.start(torch.cat(parts if self.sums is None else [*parts, self.sums]))
        self.call_count.zero_()
        if self.sums is not None:
            self.sums.zero_()

    def _take_read(self) -> None:
        if self._read.pending:
            self._snapshot = self._read.get().tolist()

    def failure(self) -> str | None:
        """Why this reward must be quarantined, or None. Syncs once (or reads ``start_read``'s copy)."""
        if self.error is not None:
            return self.error
        self._take_read()
        if bool(self._snapshot[1]) if self._snapshot is not None else bool(self.nonfinite):
            return "returned NaN or Inf"
        return None

    def pop_component_means(self) -> dict[str, float]:
        """Mean of the total reward and of each component since the last call (or up to ``start_read``);
        one transfer. Zeroes the sums."""
        if self._snapshot is None and not self._read.pending:  # no copy started: read now
            self.start_read()
        self._take_read()
        count, _, *vals = self._snapshot
        self._snapshot = None
        if self.names is None or not vals:
            return {}
        return {} if count == 0 else {k: v / count for k, v in zip(["reward", *self.names], vals)}


def _zeros_of_the_same_kind(t: torch.Tensor) -> torch.Tensor:
    """Zeros like ``t``, an inference tensor exactly when ``t`` is one (Dynamo guards on the difference)."""
    with torch.inference_mode(t.is_inference()):
        return torch.zeros_like(t)


def _capturing(device: torch.device) -> bool:
    return device.type == "cuda" and torch.cuda.is_current_stream_capturing()


def _graph_difference(eager: tuple[torch.Tensor, ...], graph: tuple[torch.Tensor, ...]) -> str | None:
    """How a compiled reward's (rows, non-finite flag, means) differ from the eager call's beyond float
    rounding (relative 1e-5 of the rows' largest magnitude), or None. One sync."""
    (rows, flag, _), (g_rows, g_flag, _) = eager, graph
    if g_rows.shape != rows.shape:
        return f"rows of shape {tuple(g_rows.shape)}, eager {tuple(rows.shape)}"
    scale = 1e-5 * (1.0 + rows.abs().amax(dim=1, keepdim=True))
    worst = ((g_rows - rows).abs() / scale).amax()
    bad_flag, worst = torch.stack([(flag != g_flag).float(), worst]).tolist()
    if bad_flag:
        return "another non-finite flag"
    return f"{worst:.1f} x the rounding tolerance" if not worst <= 1.0 else None


def check_integrity(guards: list[GuardedReward]) -> list[int]:
    """The method tables against their baseline; the runner calls it once per selection step.

    Tampering is undone, and every guard that ran reward Python since the previous check gets it as
    its error, so ``failure()`` quarantines it (one guard in ``single`` mode; in ``split`` mode every arm
    that ran eagerly or was captured since, when the change escaped the per-call check). Returns the
    indices of those guards. Raises ``sandbox.TamperError`` when the tables cannot be restored: stop the run.
    """
    suspects = [i for i, g in enumerate(guards) if g.python_calls != g.checked_python_calls]
    for g in guards:
        g.checked_python_calls = g.python_calls
    tampered, not_restored = sandbox.integrity.check_and_restore()
    if not tampered:
        return []
    reason = sandbox.short_reason(f"TamperError: changed {', '.join(tampered[:5])} (reward code may not patch torch)")
    for i in suspects:
        if guards[i].error is None:
            guards[i].error = reason
    log.error("torch method tables changed: %s; blamed: %s", ", ".join(tampered[:10]),
              ", ".join(guards[i].name for i in suspects) or "no arm ran Python since the last check")  # fmt: skip
    if not_restored:
        raise sandbox.TamperError(f"could not restore {', '.join(not_restored[:10])}: stop the run")
    return suspects
