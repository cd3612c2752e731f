"""The task API: what a task declares, and the registry that finds tasks by name.

A task is one short file (see ``envs/cartpole/task.py``): an MJCF, option overrides, and plain
functions of the env, side by side -- observations, termination, reset distribution, the **task
metric** (what the user actually cares about) and the **reward state** (the documented tensors a
reward candidate may read; that document is what a reward author or an LLM is shown).
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

import torch

from orso_warp.gym_ids import gym_id, register_gym_id  # noqa: F401  (gym_id: part of the task API)

if TYPE_CHECKING:  # sim.py imports MuJoCo Warp (seconds): a task file, `orso-warp tasks` need none of it
    from orso_warp.sim import BatchedSim


@dataclass
class PhysicsOptions:
    """MJCF ``<option>`` overrides applied on load by ``sim.load_mjcf`` (None: keep the file's value)."""

    timestep: float | None = None
    integrator: str | None = None
    """"euler", "implicitfast" or "rk4" (rk4 runs the forward pass 4x per step)."""
    solver: str | None = None
    """"newton" or "cg". PGS is not supported by MuJoCo Warp and is replaced by Newton."""
    cone: str | None = None
    """"pyramidal" or "elliptic"."""
    iterations: int | None = None
    ls_iterations: int | None = None



class TaskEnv(Protocol):
    """What a task's functions may read and write of the env (``OrsoEnv`` is one). Per-world tensors
    are (num_envs, ...) on ``device``; write them in place (captured CUDA graphs hold their addresses).
    docs/custom-tasks.md (section 3) says when each is fresh."""

    num_envs: int
    num_actions: int
    device: torch.device
    sim: BatchedSim
    """The batched simulator: torch views ``qpos`` (N, nq), ``qvel`` (N, nv), ``ctrl``, ``xpos``, ``xquat``, ..."""
    buffers: dict[str, torch.Tensor]
    """The task's own per-world buffers (what ``Task.setup`` returned); saved and restored with the sim."""
    actions: torch.Tensor
    """(N, num_actions) this step's actions, clamped to [-1, 1] (before ``action_scale``)."""
    last_terminated: torch.Tensor
    """(N,) bool, the worlds whose episode failed this step."""
    episode_length_buf: torch.Tensor
    """(N,) long, control steps of the current episode, this one included (0 after a reset)."""
    dt: float
    """The control step, s (frame_skip x the MJCF timestep)."""
    dt_tensor: torch.Tensor
    """``dt`` as a 0-dim device tensor (for reward states: no host-to-device copy per step)."""

    def rand(self, *shape: int) -> torch.Tensor:
        """Uniform [0, 1) noise from the env's own seeded generator."""

    def launch_kernel(self, kernel: Any, *args: Any) -> None:
        """One Warp kernel over the worlds; torch tensors go in as zero-copy Warp arrays."""


RewardFn = Callable[[dict[str, torch.Tensor]], tuple[torch.Tensor, dict[str, torch.Tensor]]]
"""A reward candidate: reward state -> (reward (n,), {component: (n,)})."""


@dataclass
class Task:
    """Everything that defines one task. Functions take the env and read its batched state."""

    name: str
    """Registry name, e.g. "humanoid"."""
    mjcf: Path
    """MJCF file of the model."""
    description: str
    """One sentence for humans and LLMs, e.g. "make the humanoid run forward as fast as possible"."""
    num_obs: int
    """Observation size (the "policy" group is (num_envs, num_obs))."""
    frame_skip: int
    """Physics steps per control step."""
    episode_length: int
    """Control steps before a time-out."""
    action_scale: float | list[float]
    """ctrl = clip(action, -1, 1) * action_scale (per actuator when a list)."""
    setup: Callable[[TaskEnv], dict[str, torch.Tensor]]
    """Allocates the task's persistent per-world buffers (saved/restored with the sim state)."""
    reset: Callable[[TaskEnv, torch.Tensor], None]
    """Writes qpos/qvel (and task buffers) of the worlds in the (N,) bool mask after a MuJoCo reset."""
    post_physics: Callable[[TaskEnv], None]
    """Updates task buffers from the new physics state, before termination/reward/metric are read."""
    observations: Callable[[TaskEnv], torch.Tensor]
    """(N, num_obs) float32 policy observations."""
    terminated: Callable[[TaskEnv], torch.Tensor]
    """(N,) bool: the episode failed (no bootstrapping), e.g. the robot fell."""
    task_metric: Callable[[TaskEnv], torch.Tensor]
    """(N,) per-step contribution to the task metric; reduced over the episode by ``metric_reduction``."""
    metric_reduction: Literal["mean", "sum"]
    metric_doc: str
    """What the episode metric means and its unit, e.g. "mean forward speed toward the target, m/s"."""
    reward_state: Callable[[TaskEnv], dict[str, torch.Tensor]]
    """Named tensors a reward may read. Per-world tensors have leading dim N; others are constants."""
    reward_state_doc: dict[str, str]
    """One line per reward-state name: shape and meaning. Shown to reward authors and LLMs."""
    human_reward: Path
    """Candidate file with the human-engineered reward (the practitioner's baseline)."""
    candidates_dir: Path | None = None
    """The task's default candidate set (rewards/<task>/)."""
    physics: PhysicsOptions = field(default_factory=PhysicsOptions)
    nconmax: int | None = None
    njmax: int | None = None
    needs_kinematics: bool = False
    """Refresh body poses (xpos, xquat) after every step; shipped tasks read qpos/qvel only."""
    default_num_envs: int = 4096
    metric_range: tuple[float, float] | None = None
    """(lo, hi) the task metric can span, if known and actually reached by training runs: the selectors'
    unit (docs/selection.md). None: the range of the utilities observed in the run."""
    n_iters: int = 1000
    """PPO iterations of one full training with ``default_num_envs`` worlds: what the task needs for the
    human reward to reach a good policy (docs/results.md records the learning curves behind the figure)."""
    ppo: dict[str, Any] = field(default_factory=dict)
    """PPO settings this task needs other than PPOConfig's defaults (e.g. {"num_steps_per_env": 16})."""

    def __post_init__(self) -> None:
        self.mjcf = Path(self.mjcf)
        self.human_reward = Path(self.human_reward)
        if self.metric_reduction not in ("mean", "sum"):
            raise ValueError(f"task {self.name!r}: metric_reduction must be 'mean' or 'sum'")
        # Every reward state also carries the task metric's per-step value: it is what the
        # "no design" baseline trains on, and a candidate may use it like any other signal.
        reduction = "averaged" if self.metric_reduction == "mean" else "summed"
        self.reward_state_doc.setdefault(
            "task_metric", f"(N,) per-step task metric ({reduction} over an episode it gives: {self.metric_doc})"
        )

    @property
    def constant_state_names(self) -> set[str]:
        """Reward-state names that are not per world (their documented shape does not start with N)."""
        return {k for k, doc in self.reward_state_doc.items() if not doc.startswith("(N")}

    def reward_state_markdown(self) -> str:
        """The reward-state document as a markdown table (for README, prompts)."""
        rows = [f"| `{k}` | {v} |" for k, v in self.reward_state_doc.items()]
        return "| name | shape and meaning |\n|---|---|\n" + "\n".join(rows)


_REGISTRY: dict[str, Task] = {}
_SOURCES: dict[str, Path | None] = {}
"""Task name -> the file that registered it (None: built in code, e.g. with ``dataclasses.replace``)."""
_LOADED: dict[Path, Task] = {}
"""Task files already imported by ``load_task_file`` (resolved path -> its TASK)."""


def _package_root() -> Path:
    """Where envs/ and rewards/ live: inside the installed package, or beside it in a checkout."""
    pkg = Path(__file__).resolve().parent
    return pkg if (pkg / "envs").is_dir() else pkg.parent


def shipped_path(*parts: str) -> Path:
    """Path of a shipped file, e.g. ``shipped_path("envs", "humanoid", "humanoid.xml")``."""
    return _package_root().joinpath(*parts)


def shipped_task_names() -> list[str]:
    root = shipped_path("envs")
    return sorted(p.parent.name for p in root.glob("*/task.py"))


def _same_file(a: Path | None, b: Path | None) -> bool:
    """The same task file: one path, or a byte-identical copy (a run folder's ``task/`` copy of it)."""
    if a is None or b is None:
        return False
    if a == b:
        return True
    return a.is_file() and b.is_file() and a.read_bytes() == b.read_bytes()


def register_task(task: Task, overwrite: bool = False, source: str | Path | None = None) -> Task:
    """Make ``task`` available by name: to ``get_task``/``make_env``, ``orso-warp train --task NAME`` in this
    process, and ``gymnasium.make(gym_id(task.name))``.

    ``source`` is the file that defines the task (default: the file of the module calling ``register_task``).
    Registering again from the same file (a module imported twice, or a byte-identical copy such as a run
    folder's) is a no-op that returns the task registered first; a task from another file, or built in
    code, under a taken name is an error that names both (``overwrite=True`` replaces the entry).
    """
    if not isinstance(task, Task):
        raise TypeError(f"register_task expects a Task, got {type(task).__name__}")
    if _REGISTRY.get(task.name) is task:
        return task
    if source is None:  # the caller's module: a task file that registers its own TASK at import
        caller = sys._getframe(1).f_globals.get("__file__")
        source = caller if caller and Path(caller).resolve() != Path(__file__).resolve() else None
    src = Path(source).resolve() if source is not None else None
    old = _REGISTRY.get(task.name)
    if old is not None and not overwrite:
        if _same_file(_SOURCES.get(task.name), src):
            return old  # the same file imported again: the task registered first stays
        where = _SOURCES.get(task.name) or "code"
        raise ValueError(f"a task named {task.name!r} is already registered (from {where}); {src or 'code'} defines "
                         f"another one: rename one of them, or pass overwrite=True")
    register_gym_id(task.name)
    _REGISTRY[task.name] = task
    _SOURCES[task.name] = src
    return task


def task_source(name: str) -> Path | None:
    """The file the registered task ``name`` came from (None: built in code)."""
    return _SOURCES.get(name)


def load_task_file(path: str | Path) -> Task:
    """Import a task file and return its module-level ``TASK``, registered. A file already loaded is not
    imported again: its registered task is returned."""
    path = Path(path).resolve()
    if not path.is_file():
        raise FileNotFoundError(f"task file not found: {path}")
    if path in _LOADED:
        return _LOADED[path]
    mod_name = f"orso_warp_tasks.{path.parent.name}_{path.stem}"
    spec = importlib.util.spec_from_file_location(mod_name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as e:  # the task author's bug: one line naming the file (``--debug`` shows the traceback)
        del sys.modules[mod_name]
        raise ValueError(f"task file {path} failed to import: {type(e).__name__}: {e}") from e
    task = getattr(module, "TASK", None)
    if not isinstance(task, Task):
        raise ValueError(f"{path} does not define a module-level TASK = Task(...)")
    _LOADED[path] = register_task(task, source=path)  # the task registered first, for a copy of a loaded file
    return _LOADED[path]


def get_task(name: str) -> Task:
    """A registered task, loading the shipped one from envs/<name>/task.py on first use."""
    if name in _REGISTRY:
        return _REGISTRY[name]
    if name.endswith(".py"):
        return load_task_file(name)
    shipped = shipped_path("envs", name, "task.py")
    if shipped.is_file():
        return load_task_file(shipped)
    known = sorted(set(_REGISTRY) | set(shipped_task_names()))
    raise KeyError(f"unknown task {name!r}; known tasks: {', '.join(known)}")
