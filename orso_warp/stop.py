"""Clean stops: SIGINT or SIGTERM lets the selection step in progress finish and be saved, then the run
stops with one line saying what is kept; a second signal stops at once (the last checkpoint is kept,
since every checkpoint file is replaced only by a complete new one)."""

from __future__ import annotations

import logging
import signal
import threading
from types import FrameType

log = logging.getLogger(__name__)


class StopSignals:
    """While entered (main thread only: Python delivers signals there), SIGINT/SIGTERM set ``signal``;
    the second raises KeyboardInterrupt. The previous handlers come back on exit. The CLI enters one;
    a library caller's own handling of signals is left alone (``enabled=False`` installs nothing)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self.signal: str | None = None
        """The name of the first signal received ("SIGINT", "SIGTERM"), None before one came."""
        self._previous: dict[int, object] = {}

    def __enter__(self) -> StopSignals:
        if self.enabled and threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)  # type: ignore[arg-type]
        self._previous = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = signal.Signals(signum).name
        log.warning("%s: stopping after the selection step in progress (send it again to stop at once)", self.signal)


__all__ = ["StopSignals"]
