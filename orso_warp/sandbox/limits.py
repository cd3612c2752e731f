"""Limits on one in-process reward call: a wall-clock watchdog and a memory bound, both measured.

The watchdog is a ``SIGALRM`` timer around the call (main thread only; elsewhere the call's time is
only measured afterwards). Its handler raises ``RewardTimeout`` inside the reward's Python code: reward
code has no ``try`` (the static check forbids it), so the exception always reaches the guard. A long
single C call (one huge torch op) is interrupted when it returns; the memory bound keeps such an op
from being huge. An earlier timer of the process (pytest-timeout's) keeps working: it is re-armed for
its remaining time, and if it falls due during the call its handler runs.

Memory: ``RLIMIT_DATA`` (private writable memory, what torch's CPU allocator maps) is lowered to the
process's current data size plus ``memory_mb`` for the duration of the call, on CUDA runs too (a reward's
CPU tensors), so a larger host allocation fails inside the call (torch raises) instead of taking the
machine's memory. The limit is process-wide: another thread allocating during the call shares the
headroom. GPU memory: the caching allocator's counters (host-side, no sync) before and after; a call
that grew reserved memory by more than ``memory_mb``, or left more than ``retained_mb`` allocated, is
refused afterwards (an allocation beyond the card raises inside the call).
"""

from __future__ import annotations

import _signal  # signal's functions without the enum conversions (~10 us a call on the hot path)
import os
import resource
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import torch


class RewardTimeout(Exception):
    """A reward call ran past its wall-clock limit."""


class RewardMemoryError(Exception):
    """A reward call allocated or kept more memory than its limit."""


@dataclass(frozen=True)
class CallLimits:
    """Limits of one reward call in the training process (and in the validation sandbox's calls)."""

    timeout_s: float = 10.0
    """Wall-clock limit of one call (0: none). On CUDA it bounds the Python of a call (eager calls and
    the capture of a step graph); the replayed kernels are bounded by what the capture recorded."""
    memory_mb: int = 1024
    """Most memory one call may allocate beyond what the process holds when it starts."""
    retained_mb: int = 256
    """Most memory a call may leave allocated after it returns (its outputs are a few KB)."""


@dataclass
class CallUsage:
    """What one call used (filled in when the call ends)."""

    elapsed_s: float = 0.0
    retained_mb: float = 0.0
    """Memory still allocated after the call, outputs included (CPU: data segment growth)."""
    grown_mb: float = 0.0
    """CUDA: growth of the allocator's reserved memory (a peak the call reached); CPU: as retained_mb."""

    def problem(self, limits: CallLimits) -> str | None:
        """Why this usage breaks ``limits``, or None."""
        if limits.timeout_s and self.elapsed_s > limits.timeout_s:
            return f"timed out: the call took {self.elapsed_s:.1f} s, the limit is {limits.timeout_s:g} s"
        if self.grown_mb > limits.memory_mb:
            return f"memory limit: the call grew memory by {self.grown_mb:.0f} MB, the limit is {limits.memory_mb} MB"
        if self.retained_mb > limits.retained_mb:
            return (f"memory limit: {self.retained_mb:.0f} MB still allocated after the call, the limit is "
                    f"{limits.retained_mb} MB")  # fmt: skip
        return None


_statm_fd: int | None = None


def data_bytes() -> int:
    """The process's data segment (private writable memory, what RLIMIT_DATA counts), from /proc."""
    global _statm_fd
    if _statm_fd is None:
        _statm_fd = os.open("/proc/self/statm", os.O_RDONLY)
    return int(os.pread(_statm_fd, 256, 0).split()[5]) * resource.getpagesize()


def _cuda_bytes(device: torch.device) -> tuple[int, int]:
    """(allocated, reserved) bytes of the caching allocator: host-side counters, no sync."""
    stats = torch.cuda.memory_stats_as_nested_dict(device)
    return stats["allocated_bytes"]["all"]["current"], stats["reserved_bytes"]["all"]["current"]


@contextmanager
def _watchdog(timeout_s: float, usage: CallUsage) -> Iterator[None]:
    start = time.monotonic()
    armed = timeout_s > 0 and threading.current_thread() is threading.main_thread()
    if not armed:
        try:
            yield
        finally:
            usage.elapsed_s = time.monotonic() - start
        return
    due = start + timeout_s
    earlier = _signal.getsignal(signal.SIGALRM)
    earlier_fired = False

    def on_alarm(signum, frame):
        nonlocal earlier_fired
        now = time.monotonic()
        if now >= due - 1e-3:
            raise RewardTimeout(f"timed out: the call ran longer than {timeout_s:g} s")
        earlier_fired = True  # the earlier timer's own time: its handler, then ours again
        signal.setitimer(signal.ITIMER_REAL, due - now)
        if callable(earlier):
            earlier(signum, frame)

    _signal.signal(signal.SIGALRM, on_alarm)
    old_delay, old_interval = signal.setitimer(signal.ITIMER_REAL, timeout_s)
    if 0 < old_delay < timeout_s:
        signal.setitimer(signal.ITIMER_REAL, old_delay)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        _signal.signal(signal.SIGALRM, earlier)
        usage.elapsed_s = time.monotonic() - start
        if old_delay > 0 and not earlier_fired:
            signal.setitimer(signal.ITIMER_REAL, max(old_delay - usage.elapsed_s, 1e-3), old_interval)


@contextmanager
def _memory_bound(memory_mb: int, device: torch.device, usage: CallUsage) -> Iterator[None]:
    mb = 2.0**20
    cuda = device.type == "cuda"
    if cuda:
        allocated, reserved = _cuda_bytes(device)
    before = data_bytes()
    soft, hard = resource.getrlimit(resource.RLIMIT_DATA)
    limit = before + int(memory_mb * mb)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    lowered = soft == resource.RLIM_INFINITY or limit < soft
    if lowered:  # host memory, on a CUDA run too: a reward's CPU tensors (torch.zeros(n) without device=)
        resource.setrlimit(resource.RLIMIT_DATA, (limit, hard))
    try:
        yield
    except RuntimeError as e:  # torch's CPU allocator refusing (ENOMEM under the lowered limit)
        if "can't allocate memory" in str(e):
            raise RewardMemoryError(f"memory limit: {str(e).splitlines()[0][:300]} ({memory_mb} MB per call)") from None
        raise
    except MemoryError:
        raise RewardMemoryError(f"memory limit: MemoryError ({memory_mb} MB per call)") from None
    finally:
        if lowered:
            resource.setrlimit(resource.RLIMIT_DATA, (soft, hard))
        usage.retained_mb = usage.grown_mb = (data_bytes() - before) / mb
        if cuda:
            allocated_after, reserved_after = _cuda_bytes(device)
            usage.retained_mb = max(usage.retained_mb, (allocated_after - allocated) / mb)
            usage.grown_mb = max(usage.grown_mb, (reserved_after - reserved) / mb)


@contextmanager
def bounded(limits: CallLimits, device: torch.device) -> Iterator[CallUsage]:
    """Run the body under ``limits``: raises ``RewardTimeout`` / ``RewardMemoryError`` from inside it.
    The yielded ``CallUsage`` is filled in on exit; check it with ``usage.problem(limits)``."""
    usage = CallUsage()
    with _memory_bound(limits.memory_mb, device, usage), _watchdog(limits.timeout_s, usage):
        yield usage
