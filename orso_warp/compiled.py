"""torch.compile for the batched bank's hot functions (and the traced reward graphs of
``candidates.GuardedReward``), with the eager function as the fallback.

The bank's rollout step and PPO minibatch are hundreds of small elementwise kernels (log-probs, KL,
clipped losses, Adam, and their backward) around a few batched matmuls; on a GPU each kernel costs a
few microseconds however small it is, so their count, not the arithmetic, sets the learner's time.
TorchInductor fuses them into a handful of kernels. The compiled functions run inside the bank's CUDA
graphs: they compile on their first (eager, warm-up) call, and the capture records the fused kernels.

Compilation needs a working backend (Triton on CUDA, a C++ compiler on the CPU); where it fails, the
function runs eagerly from then on and the reason is logged, so ``learner_compile`` never stops a run.
Each bank of other shapes compiles anew (``dynamic=False``): past Dynamo's ``recompile_limit`` per
function (8), a process that builds many such banks runs the later ones eagerly, with torch's warning.
The reward graphs compile with ``dynamic=True`` (one compilation for every block size), each graph module
its own function for Dynamo.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TypeVar

import torch
from torch.fx.experimental import _config as fx_config

log = logging.getLogger(__name__)

F = TypeVar("F", bound=Callable)


class CompiledWithFallback:
    """``fn`` through ``torch.compile(fullgraph=True, dynamic=dynamic)``; eager ``fn`` if that ever fails.
    ``dynamic``: one compilation for every size (the traced reward graphs of ``candidates.GuardedReward``,
    called on views of blocks of slots whose sizes and offsets change between selection steps), compiled
    without duck sizing: Dynamo would otherwise tie equal sizes and offsets of the inputs together (a block of
    2048 worlds at offset 2048) and recompile at every call that breaks the tie, up to its recompile limit.
    The bank's functions have fixed shapes."""

    def __init__(self, fn: Callable, name: str, mode: str = "default", dynamic: bool = False):
        self.fn, self.name, self.dynamic = fn, name, dynamic
        # (max-autotune without Inductor's own CUDA graphs: the bank captures its own around these calls)
        self._compiled = torch.compile(fn, fullgraph=True, dynamic=dynamic,
                                       mode="max-autotune-no-cudagraphs" if mode == "max-autotune" else None)
        self.error: str | None = None
        """Why compilation failed (then every call runs ``fn`` eagerly)."""

    def __call__(self, *args, **kwargs):
        if self.error is not None:
            return self.fn(*args, **kwargs)
        try:
            if self.dynamic:  # (the setting is read when Dynamo compiles: on a first call or a recompilation)
                with fx_config.patch(use_duck_shape=False):
                    return self._compiled(*args, **kwargs)
            return self._compiled(*args, **kwargs)
        except Exception as e:  # noqa: BLE001 - compilation problems of any kind fall back to the same math
            if not _is_compile_error(e):
                raise
            self.error = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            log.warning("torch.compile of %s failed, running it eagerly from now on: %s", self.name, self.error)
            return self.fn(*args, **kwargs)


def _is_compile_error(e: BaseException) -> bool:
    """An error of Dynamo / Inductor (tracing, code generation, a missing compiler), not of the math."""
    from torch._dynamo.exc import TorchDynamoException

    return isinstance(e, TorchDynamoException) or type(e).__module__.startswith(("torch._dynamo", "torch._inductor"))


def compiled(fn: F, name: str, enabled: bool, mode: str = "default") -> F:
    """``fn`` compiled (see the module docstring; ``mode`` "default" or "max-autotune") when ``enabled``,
    else ``fn`` itself."""
    return CompiledWithFallback(fn, name, mode) if enabled else fn  # type: ignore[return-value]


__all__ = ["CompiledWithFallback", "compiled"]
