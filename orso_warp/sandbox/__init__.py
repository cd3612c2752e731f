"""Untrusted reward code (LLM or file candidates): what it may do, and what is done to contain it.

A candidate is ``compute_reward(state) -> (reward (N,), {component: (N,)})``. It runs inside the
training process, on the GPU, in the captured step graph. The contract: **a reward is a pure function
of a private copy of its state, whose only effect is its return value.**

Modules, by role:

- ``checker``: the static check (``check_source``), an allow-list over the AST.
- ``restricted``: restricted compilation (``compile_reward``): exec with safe builtins only, then a
  check that the module namespace holds only imports, its own functions and immutable constants.
- ``calls``: one call (``call_reward``): a private copy of the state, a fixed mode, the limits, and
  the checks after the call (method tables, writes to the inputs). Validation and training share it.
- ``limits``: the per-call wall-clock watchdog and memory bound (``CallLimits``).
- ``integrity``: the runtime check of torch's / ``torch.Tensor``'s method tables, and their restore.
- ``outputs``: the output contract (``output_problem``, ``check_step_output``), bounded reasons.
- ``isolation``: validation in a forked, rlimited process (``validate_rewards``); ``server.py`` is its
  entry script.

Threat model
------------
The attacker writes the reward source (an LLM, or a file someone hands you) and wants to (a) get
selected without doing the task, (b) harm other arms or the run, (c) reach the machine. The run's own
code, the task files and the simulator are trusted.

Defended:

- *The OS and the machine.* Imports are ``torch``, ``math`` and inert ``typing`` names; ``torch.X``
  paths come from an allow-list of pure tensor functions (no file, process, network, serialization,
  RNG-state, config, jit or cuda namespaces); no name or attribute starting with ``_``, no denied
  attribute (storage, pointers, numpy, hooks, ``format``, frame/code attributes, RNG methods such as
  ``uniform_``); builtins from a short list (no ``open``, ``getattr``, ``exec``, ``type``).
- *Shared state and monkey-patching.* No attribute assignment or deletion of any kind, no ``global``/
  ``nonlocal``/``del``, module-level names only constants (numbers, strings, tuples, dtypes: checked in
  the AST and again after exec), default arguments only constants. So nothing survives a call, and
  no class or module object can be changed through an alias. Behind that, ``integrity`` compares the
  method tables with a baseline taken before any candidate ran: after every eager call (``torch.Tensor``,
  the offender is known), and across torch/math/builtins before and after validation and once per
  selection step (``candidates.check_integrity``); a change is undone and the offender quarantined, or
  the run is stopped when it cannot be undone.
- *Writes into the simulator, the task metric, other arms.* Each call gets fresh tensors
  (``calls.private_state``): its own storage, contiguous, ordinary (not inference) tensors; on CUDA the
  copies are kernels of the captured step graph. Writes through ``.data``, views or re-strides reach
  only those copies. A write into the inputs is still refused (``modified state[...] in place``).
  A compiled reward (``OrsoConfig.reward_compile``) is a traced graph of ATen operators instead
  (``calls.trace_reward``: its Python run once on fake tensors, under the same limits and checks), refused
  if any operator in it writes, but for the guard's own sums that the guard's code (traced with it) adds
  to: it reads the live state and writes only its outputs and those sums, without copies.
- *Behaving in validation, misbehaving in training by testing its inputs.* Validation calls a reward
  the same way (``call_reward``), on states of the run's task recorded at the run's batch sizes; on a
  CUDA run an in-process trial on the run's device follows the CPU sandbox
  (``candidates.validate_candidates``). With no state across calls a reward cannot count its calls.
- *Hangs, slow calls, memory.* In the sandbox: rlimits (address space, CPU, no file writes, no core)
  and a kill. In training: ``limits.CallLimits`` per call (a ``SIGALRM`` watchdog; CPU: ``RLIMIT_DATA``
  lowered for the call; CUDA: allocator counters), the time and memory of every validation call
  recorded (``ValidationResult.call_ms_max`` / ``retained_mb_max``).
- *Output.* Every call, inside the guard: a tensor, floating, on the run's device, shape (N,), the
  component names fixed at validation (at most 32, 1-64 plain characters), each (N,) and real; NaN/Inf
  in worlds that are not diverged is a device-side flag read once per PPO iteration. Diverged worlds
  (``sim.unstable_worlds()``) are masked before that check: NaN physics is not the reward's fault.
- *Text.* Reasons are one line of at most 2 kB (``outputs.short_reason``) wherever they are kept.

Not defended:

- *Reward hacking by design.* A reward that is honest on random-action states and lies on the states
  of a trained policy cannot be told apart by any check of its code or of its outputs on other states;
  that is ORSO's job (the task metric, never the candidate's reward, decides selection).
- *GPU time of a captured replay.* On CUDA the step graph replays the kernels the capture recorded; the
  watchdog bounds the Python (eager calls and the capture), not the replayed kernels. One very costly
  kernel (a huge matmul within the memory bound) slows every step; validation reports its call time.
- *Process-wide limits.* ``RLIMIT_DATA`` applies to the whole process during a call: another thread that
  allocates during it shares the headroom. The watchdog needs the main thread (elsewhere a call's time
  is only measured after it returns).
- *Denial of service within the limits.* A reward may be slow (up to the watchdog) or use memory (up to
  the bound) on every call; validation measures both, the run does not compare them across arms.
- *Bugs in torch or the interpreter* reachable through allowed operations (e.g. a crash in an op); the
  sandbox process contains them during validation, training does not.

Why in-process, not a process per reward: a reward runs every env step, thousands of times a second,
on the batch the simulator has on the GPU, inside the captured step graph. A process per reward would
mean an IPC round trip and a copy of the state each step, a CUDA context per candidate (or CUDA IPC
handles, which then expose the simulator's memory to that process again), and no graph capture of the
step: several times the step's cost (docs/benchmarks.md: the eager step of the small tasks is already
host-bound). The separate process is used where it is cheap and where crashes are expected: validation.
"""

from . import integrity  # noqa: F401  (first: the method-table baseline is taken before any reward runs)
from .calls import InPlaceWriteError, NotTraceable, call_mode, call_reward, private_state, trace_reward
from .checker import (
    DENIED_ATTRS,
    MODULE_NAMES,
    SAFE_BUILTINS,
    TORCH_ALLOWED,
    TYPING_ALLOWED,
    UnsafeCodeError,
    check_source,
)
from .integrity import TamperError
from .isolation import ValidationResult, describe_exception, evaluate_reward, run_limited, validate_rewards
from .limits import CallLimits, CallUsage, RewardMemoryError, RewardTimeout
from .outputs import (
    MAX_COMPONENTS,
    MAX_REASON_CHARS,
    check_step_output,
    output_problem,
    return_problem,
    short_reason,
)
from .restricted import compile_reward

__all__ = [
    "DENIED_ATTRS",
    "MAX_COMPONENTS",
    "MAX_REASON_CHARS",
    "MODULE_NAMES",
    "SAFE_BUILTINS",
    "TORCH_ALLOWED",
    "TYPING_ALLOWED",
    "CallLimits",
    "CallUsage",
    "InPlaceWriteError",
    "NotTraceable",
    "RewardMemoryError",
    "RewardTimeout",
    "TamperError",
    "UnsafeCodeError",
    "ValidationResult",
    "call_mode",
    "call_reward",
    "check_source",
    "check_step_output",
    "compile_reward",
    "describe_exception",
    "evaluate_reward",
    "integrity",
    "output_problem",
    "private_state",
    "return_problem",
    "run_limited",
    "short_reason",
    "trace_reward",
    "validate_rewards",
]
