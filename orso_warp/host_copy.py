"""Device numbers read on the host later, not at once: a copy enqueued on the stream, waited for when read.

Every PPO iteration the loop reads a few numbers back (the update's losses, the per-arm task-metric
sums, each reward's component sums and non-finite flag). Read at once, each read waits for the GPU to
drain, and the GPU then idles while the host does the iteration's bookkeeping (curves, TensorBoard
scalars, the integrity check: milliseconds of Python per arm). Started right after the work that makes
them, the copies let the loop launch the next rollout first and do the bookkeeping while the GPU runs it
(``orso.py``). On the CPU the copy is made at once.
"""

from __future__ import annotations

import torch


class HostCopy:
    """One device tensor's values on the host: ``start`` enqueues the copy (into pinned memory, after the
    work already on the current stream), ``get`` waits for that copy alone and returns the host tensor.
    The buffer is reused: a ``start`` replaces the values of one never read."""

    def __init__(self) -> None:
        self._buf: torch.Tensor | None = None
        self._done: torch.cuda.Event | None = None
        self.pending = False

    def start(self, src: torch.Tensor) -> None:
        if self.pending and self._done is not None:
            self._done.synchronize()  # the pinned buffer is being written: let that copy land first
        if src.device.type != "cuda":
            self._buf, self._done = src.detach().clone(), None
        else:
            if self._buf is None or self._buf.shape != src.shape or self._buf.dtype != src.dtype:
                self._buf = torch.empty(src.shape, dtype=src.dtype, pin_memory=True)
            self._buf.copy_(src.detach(), non_blocking=True)
            self._done = torch.cuda.Event()
            self._done.record()
        self.pending = True

    def get(self) -> torch.Tensor:
        """The values of the last ``start`` (waits for their copy; later reads return the same tensor)."""
        if self._buf is None:
            raise RuntimeError("HostCopy.get before start")
        if self._done is not None:
            self._done.synchronize()
        self.pending = False
        return self._buf


__all__ = ["HostCopy"]
