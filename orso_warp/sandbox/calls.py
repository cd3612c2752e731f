"""One call of untrusted reward code: a private copy of its state, a fixed mode, limits, checks after.

Validation (the sandbox process, the in-process trial) and training (``candidates.GuardedReward``)
call a reward only through ``call_reward``, so a reward sees the same kind of input everywhere:
fresh, contiguous, ordinary tensors (never inference tensors, never views of the simulator's, the
task metric's or another arm's buffers), grad off, inference mode off. Its writes, views and
re-strides reach only its own copies. On CUDA the copies are part of the captured step graph:
each replay refills them from the live state.

``trace_reward`` is the other way to call it (``GuardedReward(..., compile=True)``): one call traced into
a graph of ATen operators, the reward's Python run once on fake tensors under the same mode, limits and
checks; the graph is refused if any of its operators writes (functionalized, an input write would be one),
except into the caller's own accumulators, so it reads the live state, writes only its outputs (and the
guard's sums), and needs no private copy.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable

import torch

from . import integrity
from .limits import CallLimits, CallUsage, RewardMemoryError, RewardTimeout, bounded

_IMMUTABLE = (type(None), bool, int, float, complex, str, bytes, torch.dtype, torch.device)


class InPlaceWriteError(Exception):
    """The reward wrote into its input tensors (its private copies; nothing else saw the write)."""


def private_state(state: dict[str, object], grouped: bool | None = None) -> dict[str, object]:
    """A fresh copy of ``state`` for one call: every tensor in new memory, contiguous.

    ``grouped`` (default: when the state is on a GPU): the tensors of one dtype are copied by one ``torch.cat`` into a fresh flat buffer (one
    kernel per dtype instead of one per tensor, plus one per non-contiguous multi-dim source: the step
    graph stays short) and handed out as its pieces (views of that buffer, so a write into one bumps
    the version counter of all: ``call_reward`` tells them apart by value). The layout
    depends only on the names, dtypes and shapes, never on how the source tensors are strided, so a
    reward cannot tell a recorded state from a live one. On the CPU one ``clone`` per tensor costs less
    host time than the grouped copy's views (CPU steps are host-bound). Call it with inference mode off
    (``call_mode``): the copies must be ordinary tensors.
    """
    if grouped is None:
        grouped = any(isinstance(v, torch.Tensor) and v.is_cuda for v in state.values())
    out: dict[str, object] = {}
    groups: dict[tuple[torch.dtype, torch.device], list[tuple[str, torch.Tensor]]] = {}
    for k, v in state.items():
        if not isinstance(v, torch.Tensor):
            out[k] = v if isinstance(v, _IMMUTABLE) else copy.deepcopy(v)
        elif grouped:
            groups.setdefault((v.dtype, v.device), []).append((k, v))
        else:
            out[k] = v.clone(memory_format=torch.contiguous_format)
    for members in groups.values():
        if len(members) == 1:
            k, v = members[0]
            out[k] = v.clone(memory_format=torch.contiguous_format)
            continue
        flat = torch.cat([v.reshape(-1) for _, v in members])
        pieces = flat.split([v.numel() for _, v in members])
        for (k, v), piece in zip(members, pieces):
            out[k] = piece.view(v.shape)
    return {k: out[k] for k in state}


def _undo_tensor_class_patches() -> None:
    tampered = integrity.BASELINE.tensor_class_tampered()
    if tampered:
        not_restored = integrity.restore()
        raise integrity.TamperError(
            f"changed {', '.join(tampered[:5])} (reward code may not patch shared classes); "
            + (f"could not restore {', '.join(not_restored[:5])}" if not_restored else "restored")
        )


def _differs(a: torch.Tensor, b: object) -> bool:
    if not isinstance(b, torch.Tensor) or a.shape != b.shape:
        return True
    same = a == b
    if a.is_floating_point():
        same |= torch.isnan(a) & torch.isnan(b)
    return not bool(same.all())


class call_mode:  # noqa: N801 - a context manager, used as ``with call_mode():``
    """Inference mode off, grad off: the one mode reward code runs in (validation and training alike)."""

    def __enter__(self) -> None:
        self._inference = torch.inference_mode(False)
        self._grad = torch.no_grad()
        self._inference.__enter__()
        self._grad.__enter__()

    def __exit__(self, *exc) -> None:
        self._grad.__exit__(*exc)
        self._inference.__exit__(*exc)


class NotTraceable(Exception):
    """The reward cannot run as a traced graph (it branches on tensor values, writes into a tensor, uses
    an operator the tracer lacks): it runs eagerly through ``call_reward``."""


def trace_reward(
    fn: Callable[..., object], example_inputs: list[torch.Tensor], limits: CallLimits, device: torch.device,
    writable: int = 0,
) -> torch.fx.GraphModule:
    """``fn(*example_inputs)`` (reward code and whatever trusted code ``fn`` wraps around it) traced into one
    functional ATen graph with symbolic sizes (``make_fx``, ``tracing_mode="symbolic"``: one graph for every
    batch size), in ``call_mode`` and under ``limits``, on fresh copies of ``example_inputs``.

    Raises ``NotTraceable`` (with the tracer's reason) when it cannot be traced or its graph would write
    anything but its outputs and the last ``writable`` inputs (the caller's own accumulators, which its
    trusted code updates in place); what ``call_reward`` raises for the limits and the method tables. Branches
    of ``fn``'s Python are frozen as they were taken, as in a CUDA graph capture: the caller compares the
    graph with an eager call before trusting it at a size.
    """
    from torch.func import functionalize
    from torch.fx.experimental.proxy_tensor import make_fx

    _warm_tracer()
    try:
        with call_mode():
            copies = [v.clone(memory_format=torch.contiguous_format) for v in example_inputs]
            with bounded(limits, device) as usage:
                try:
                    graph = make_fx(functionalize(fn, remove="mutations_and_views"), tracing_mode="symbolic")(*copies)
                except (RewardTimeout, RewardMemoryError, integrity.TamperError):
                    raise
                except Exception as e:  # noqa: BLE001 - anything the tracer cannot follow: the eager path
                    raise NotTraceable(f"{type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}"
                                       ) from None  # fmt: skip
    finally:
        _undo_tensor_class_patches()
    problem = usage.problem(limits)
    if problem is not None:
        raise RewardMemoryError(problem) if problem.startswith("memory") else RewardTimeout(problem)
    problem = graph_problem(graph, writable)
    if problem is not None:
        raise NotTraceable(problem)
    return graph


@functools.cache
def _warm_tracer() -> None:
    """Trace a trivial function once per process, outside any reward's limits: the tracer's first use imports
    and sets up its symbolic-shape machinery (~1.5 s on a 2-core machine), which is not the reward's time."""
    from torch.func import functionalize
    from torch.fx.experimental.proxy_tensor import make_fx

    make_fx(functionalize(lambda x: (x * 2.0).sum(dim=1)), tracing_mode="symbolic")(torch.ones(3, 2))


_SIZE_ARITHMETIC = ("_operator", "math", "torch.sym_float", "torch.fx.experimental.sym_node")


def graph_problem(graph: torch.fx.GraphModule, writable: int = 0) -> str | None:
    """Why a traced reward graph may not run on the live state, or None: every node must be an input, a
    constant, an ATen operator that writes nothing (its schema has no mutable argument: no in-place, ``out=``
    or ``resize_`` form), or arithmetic on sizes; so it writes only its outputs. The one exception: a
    functionalized update of one of the last ``writable`` inputs (``copy_`` into that input itself)."""
    inputs = [n for n in graph.graph.nodes if n.op == "placeholder"]
    own = set(inputs[len(inputs) - writable:]) if writable else set()
    for node in graph.graph.nodes:
        if node.op in ("placeholder", "output", "get_attr"):
            continue
        target = node.target
        if node.op == "call_function" and isinstance(target, torch._ops.OpOverload):
            if target._schema.is_mutable and not (target is torch.ops.aten.copy_.default and node.args[0] in own):
                return f"its graph writes into a tensor ({target})"
            continue
        if node.op == "call_function" and getattr(target, "__module__", None) in _SIZE_ARITHMETIC:
            continue
        return f"its graph calls {node.op} {target!r}, not an ATen operator"
    return None


def call_reward(
    fn: Callable[[dict], object], state: dict[str, object], limits: CallLimits, device: torch.device
) -> tuple[object, CallUsage]:
    """``fn`` on a private copy of ``state`` under ``limits``; returns its output and what it used.

    Raises what ``fn`` raises, ``RewardTimeout`` / ``RewardMemoryError`` (limits), ``TamperError`` (it
    changed ``torch.Tensor``'s method table: undone before raising) or ``InPlaceWriteError``.
    The output is not checked here (``outputs.output_problem``).
    """
    try:
        with call_mode():
            private = private_state(state)
            versions = [(k, v, v._version) for k, v in private.items() if isinstance(v, torch.Tensor)]
            with bounded(limits, device) as usage:
                out = fn(private)
    finally:  # also after a raise: a patch must not outlive the call that made it
        _undo_tensor_class_patches()
    written = [k for k, v, ver in versions if v._version != ver]
    if len(written) > 1:  # pieces of one buffer share a version counter: name the ones whose values changed
        written = [k for k in written if _differs(private[k], state[k])] or written
    if written:
        raise InPlaceWriteError(f"modified state['{written[0]}'] in place (reward code must not write to its inputs; "
                                "the write reached only its own copy)")  # fmt: skip
    problem = usage.problem(limits)
    if problem is not None:
        raise RewardMemoryError(problem) if problem.startswith("memory") else RewardTimeout(problem)
    return out, usage
