"""CUDA graphs of torch (and Warp) work: run eagerly first, then capture once and replay.

Python launches each torch op separately (~5-10 us of host time per op); a graph replays hundreds of
small kernels for one launch. Used by the env step (actions in; observations, rewards, termination,
resets out) and by the batched arm bank (rollout and update).

A graph replays the kernels it recorded, on the addresses it recorded: inputs must be written in
place into the tensors the capture read, and the outputs are the same tensors on every replay
(overwritten by the next one). Python code inside ``fn`` runs only at capture: branches taken then
are frozen, and anything that makes the host wait for the GPU (``.item()``, ``bool(t)``, ``if
t.any():``) cannot be captured at all.
"""

from __future__ import annotations

import gc
import logging
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Generic, TypeVar

import torch

log = logging.getLogger(__name__)

T = TypeVar("T")

_captures_in_progress = 0


def is_capture_failure(e: BaseException) -> bool:
    """Whether ``e``, raised inside a capture, is the capture's fault: a CUDA call a capture cannot hold
    (a host sync such as ``.item()`` or ``if t.any():`` raises ``torch.AcceleratorError``), not a bug of
    the code being captured. The reward guard passes these on to the capture and quarantines the rest."""
    return _captures_in_progress > 0 and (isinstance(e, torch.AcceleratorError) or "captur" in str(e).lower())


@contextmanager
def no_garbage_collection() -> Iterator[None]:
    """Python's cyclic garbage collector off for a capture. A collection can run at any allocation; one
    during a capture may free an older run's CUDA graph, event or Warp module, whose destructor makes a CUDA
    call a capture cannot hold: the capture is invalidated inside a destructor and the process aborts
    ("terminate called ... cudaErrorStreamCaptureInvalidated"; seen with compiled rewards, whose Dynamo
    caches leave reference cycles). The garbage is collected after the capture instead."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _end_generator_capture(generators: tuple[torch.Generator, ...], stream: torch.cuda.Stream) -> None:
    """Take ``generators`` out of capture mode after a capture that CUDA invalidated.

    Torch ends a generator's capture mode only when ``capture_end`` succeeds; after an invalidated
    capture every later draw from it raises ("Offset increment outside graph capture"). An empty
    capture with the generators registered begins and ends that mode cleanly; it draws nothing.
    """
    if not generators:
        return
    empty = torch.cuda.CUDAGraph()
    for g in generators:
        empty.register_generator_state(g)
    with torch.cuda.stream(stream), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch warns that the graph is empty: it is meant to be
        empty.capture_begin(capture_error_mode="thread_local")
        empty.capture_end()


class GraphedCall(Generic[T]):
    """``fn()`` run eagerly on its first ``warmup`` calls, then captured as a CUDA graph and replayed.

    ``stream``: where warm-up and capture run (a side stream, or the stream Warp launches on when
    ``fn`` also launches Warp kernels: they are captured only if they go to the capturing stream).
    ``generators``: torch generators ``fn`` draws from, registered so each replay draws fresh numbers.
    ``fallback_to_eager``: if the capture fails, log why and run ``fn`` eagerly from then on
    (else raise). Returns ``fn``'s outputs; after capture, the same tensors on every call.
    """

    def __init__(
        self,
        fn: Callable[[], T],
        name: str,
        stream: torch.cuda.Stream | None,
        enabled: bool = True,
        warmup: int = 1,
        generators: tuple[torch.Generator, ...] = (),
        fallback_to_eager: bool = False,
        hint: str = "",
    ):
        self.fn, self.name, self.stream = fn, name, stream
        self.enabled = enabled and stream is not None
        self.warmup, self.generators, self.fallback_to_eager = warmup, generators, fallback_to_eager
        self.hint = hint
        """Added to the error raised when a capture fails (without ``fallback_to_eager``)."""
        self.graph: torch.cuda.CUDAGraph | None = None
        self.outputs: T | None = None
        self.eager_calls = 0
        self.capture_error: str | None = None
        """Why the capture failed (then every call runs eagerly)."""

    @property
    def captured(self) -> bool:
        return self.graph is not None

    def __call__(self) -> T:
        if self.graph is not None:
            self.graph.replay()
            return self.outputs  # type: ignore[return-value]
        if not self.enabled or self.capture_error is not None:
            return self.fn()
        if self.eager_calls < self.warmup:  # real work, and lazy CUDA state (kernels, handles) initialised
            self.eager_calls += 1
            return self._on_stream(self.fn)
        return self._capture()

    def _on_stream(self, fn: Callable[[], T]) -> T:
        assert self.stream is not None
        self.stream.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(self.stream):
            out = fn()
        torch.cuda.current_stream().wait_stream(self.stream)
        return out

    def _capture(self) -> T:
        global _captures_in_progress
        graph = torch.cuda.CUDAGraph()
        self.stream.wait_stream(torch.cuda.current_stream())  # type: ignore[union-attr]
        _captures_in_progress += 1
        error: Exception | None = None
        try:
            for g in self.generators:
                graph.register_generator_state(g)
            # capture_begin/end rather than torch.cuda.graph(), which also runs gc.collect() and
            # empty_cache() per capture (~0.1 s; the env captures one graph per reward-slot layout).
            with torch.cuda.stream(self.stream), no_garbage_collection():
                graph.capture_begin(capture_error_mode="thread_local")
                try:
                    outputs = self.fn()
                except BaseException:
                    self._end_capture(graph, reraise=False)  # the capture is void; report fn's error
                    raise
                self._end_capture(graph, reraise=True)
        except Exception as e:
            error = e
        finally:
            _captures_in_progress -= 1
        if error is not None:
            if not self.fallback_to_eager:
                raise RuntimeError(
                    f"CUDA graph capture of {self.name!r} failed ({type(error).__name__}: {error}). {self.hint}".rstrip()
                ) from error
            self.capture_error = f"{type(error).__name__}: {error}"
            log.warning("CUDA graph capture of %s failed, running it eagerly from now on: %s", self.name, self.capture_error)
            return self.fn()  # the capture recorded but did not execute: do the work now, as an eager call
        torch.cuda.current_stream().wait_stream(self.stream)  # type: ignore[arg-type]
        self.graph, self.outputs = graph, outputs
        graph.replay()  # the capture recorded without executing
        return outputs

    def _end_capture(self, graph: torch.cuda.CUDAGraph, reraise: bool) -> None:
        try:
            graph.capture_end()
        except Exception:  # CUDA invalidated the capture (fn made a call that a capture cannot hold)
            _end_generator_capture(self.generators, self.stream)  # type: ignore[arg-type]
            if reraise:
                raise
