"""Clean stops: SIGINT or SIGTERM lets the selection step in progress finish and be saved, then the run
stops with one line saying what is kept; a second signal stops at once (the last checkpoint is kept,
since every checkpoint file is replaced only by a complete new one).

The second signal ends the process from the handler (``os._exit``) instead of raising KeyboardInterrupt:
Python runs a handler wherever the main thread happens to be, and an exception raised inside a weakref
finalizer or an atexit callback is printed as a traceback and swallowed, not propagated."""

from __future__ import annotations

import logging
import os
import signal
import threading
from collections.abc import Callable
from types import FrameType

log = logging.getLogger(__name__)


class StopSignals:
    """While entered (main thread only: Python delivers signals there), SIGINT/SIGTERM set ``signal``;
    the second ends the process at once (exit status 128 + the first one's number) after ``at_once`` (set by the
    run: it gives the folder back and returns the line to print). The previous handlers come back on
    exit unless a signal came: the process is then ending, and a late second Ctrl-C must not become a
    KeyboardInterrupt inside an exit handler. The CLI enters one; a library caller's own handling of
    signals is left alone (``enabled=False`` installs nothing)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self.signal: str | None = None
        """The name of the first signal received ("SIGINT", "SIGTERM"), None before one came."""
        self.at_once: Callable[[str], str] | None = None
        """Called with the first signal's name by a second signal, right before the process exits."""
        self._previous: dict[int, object] = {}

    def __enter__(self) -> StopSignals:
        if self.enabled and threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, signal.SIG_IGN if self.signal is not None else handler)  # type: ignore[arg-type]
        self._previous = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signal is None:
            self.signal = signal.Signals(signum).name
            log.warning("%s: stopping after the selection step in progress (send it again to stop at once)",
                        self.signal)
            return
        line = f"stopped by {self.signal}"
        try:
            if self.at_once is not None:
                line = self.at_once(self.signal)
        finally:  # whatever at_once did: one line, then out (no exit handler runs)
            os.write(2, f"orso-warp: {line}\n".encode())
            os._exit(128 + signal.Signals[self.signal])  # the first signal's status, as a clean stop has


__all__ = ["StopSignals"]
