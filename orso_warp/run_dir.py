"""The run folder: everything a run writes, and nothing it computed is lost on a kill.

    RUN_DIR/
      config.json          resolved configuration (what --resume rebuilds the run from)
      task/                a task given as a file: its copy (task_copy.py; record, export, --resume load it)
      started              written last by a run's start-up: without it the folder never finished
                           starting, and a new ``train --run-dir`` may start it again
      lock                 held (flock) by the one process that uses the folder; its pid and host
      candidates/          each candidate's code; validation.json with every rejection and its reason
      history.jsonl        one row per selection step (allocation, per-arm task metric, selector state)
      state.pt             resume checkpoint after the last completed selection step (written atomically,
                           checksummed: checkpoint.py); the start-up writes the first one
      arms/<k>_<name>.pt   per-arm rsl-rl checkpoint (actor/critic/optimizer state dicts)
      tb/                  TensorBoard logs
      timeline.mcap        the selection as MCAP for Foxglove
      summary.json, plot.png
      provenance.json      commit, package versions, device and date the run started with
      run.log              the package's log, tracebacks included
      episodes/*.mcap      recorded episodes of the best arm
"""

from __future__ import annotations

import fcntl
import json
import logging
import math
import os
import shutil
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import torch

from orso_warp.config import env_world_size

log = logging.getLogger(__name__)


class RunFolderError(ValueError):
    """A run folder that cannot be used as it is (busy, damaged, half started): the message names the
    file and the next step."""


def atomic_write(path: Path, write: Callable[[Path], None]) -> Path:
    """Run ``write(tmp)`` on a temporary file beside ``path``, fsync it, then rename it onto ``path``:
    readers only ever see whole files, and the previous file stays intact until the new one is complete.
    On any failure the temporary file is removed; an OS error (a full disk) names the path and its cause."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise write_error(path, e) from e
        raise
    return path


def file_identity(path: Path) -> tuple[int, int] | None:
    """(inode, mtime) of ``path``, None if missing: changes when ``atomic_write`` replaces the file."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return st.st_ino, st.st_mtime_ns


def write_error(path: Path, e: OSError) -> OSError:
    """``e`` as one line naming the file and the cause (torch and shutil errors often name neither)."""
    cause = os.strerror(e.errno) if e.errno else str(e)
    kept = " (the previous file is kept)" if Path(path).exists() else ""
    return OSError(e.errno, f"cannot write {path}: {cause}{kept}")


def atomic_write_json(path: Path, obj: Any) -> Path:
    """``obj`` as indented JSON (non-finite floats as null, see ``json_safe``), written atomically."""
    data = json.dumps(json_safe(obj), indent=2, default=_json_default).encode()
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def _json_default(o: Any) -> Any:
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, torch.Tensor):
        return o.tolist()
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def json_safe(x: Any) -> Any:
    """Floats that JSON cannot hold (inf, nan) become None; containers recursively."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return x


class RunLock:
    """One process per run folder: an exclusive ``flock`` on RUN/lock, which names its holder.

    The kernel drops the lock when its process ends however it ends, so a lock file whose process is
    gone (it still names it) is only reported and taken over."""

    def __init__(self, path: Path):
        self.path = path
        self._file: IO[str] | None = None

    def acquire(self, command: str) -> RunLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        f = open(self.path, "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            f.close()
            raise RunFolderError(f"{self.path.parent} is in use by {holder}: wait for it to end or stop it "
                                 "(one process per run folder)") from None
        f.seek(0)
        stale = f.read().strip()
        if stale:
            log.warning("%s: taking over the lock left by %s (that process is gone)", self.path, stale)
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()} on {socket.gethostname()} ({command}, since {time.strftime('%Y-%m-%d %H:%M:%S')})\n")
        f.flush()
        self._file = f
        return self

    def release(self) -> None:
        """Empty the file (no holder) and drop the lock; the file stays so that no second one is made."""
        if self._file is None:
            return
        self._file.truncate(0)
        self._file.close()  # closing drops the flock
        self._file = None


class RunDir:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.candidates = self.path / "candidates"
        self.arms = self.path / "arms"
        self.episodes = self.path / "episodes"
        self.tb = self.path / "tb"
        self.config = self.path / "config.json"
        self.history = self.path / "history.jsonl"
        self.state = self.path / "state.pt"
        self.summary = self.path / "summary.json"
        self.plot = self.path / "plot.png"
        self.timeline = self.path / "timeline.mcap"
        self.provenance = self.path / "provenance.json"
        self.log = self.path / "run.log"
        self.started = self.path / "started"
        self.lock_file = self.path / "lock"

    STARTUP_FILES = ("config.json", "provenance.json", "state.pt", "history.jsonl", "timeline.mcap")
    STARTUP_DIRS = ("candidates", "arms", "validation", "tb", "task")
    """What a start-up (and the steps after it) writes: cleared when a half-started folder starts again."""

    def create(self) -> RunDir:
        for p in (self.path, self.candidates, self.arms):
            p.mkdir(parents=True, exist_ok=True)
        return self

    def exists(self) -> bool:
        """A run whose start-up finished: it can be resumed, recorded, exported."""
        return self.started.is_file()

    def claim(self, command: str, new: bool) -> RunLock:
        """Hold the folder's lock for this process; a new run also needs a folder without a started run
        (one that never finished starting is cleared and started again), a resumed one a started run."""
        if not new and not self.path.is_dir():  # checked first: taking the lock would create the folder
            raise FileNotFoundError(f"no run to resume in {self.path} (no such folder)")
        lock = RunLock(self.lock_file).acquire(command)
        try:
            if new and self.exists():
                raise FileExistsError(f"{self.path} already holds a run; use --resume or another --run-dir")
            if not new and not self.exists():
                raise RunFolderError(self._not_started())
            if new and self.config.is_file():
                log.warning("%s never finished starting (no %s): starting it again", self.path, self.started.name)
                for name in self.STARTUP_FILES:
                    (self.path / name).unlink(missing_ok=True)
                for name in self.STARTUP_DIRS:
                    shutil.rmtree(self.path / name, ignore_errors=True)
            self.create()
        except BaseException:
            lock.release()
            raise
        return lock

    def _not_started(self) -> str:
        if not self.config.is_file():
            return f"no run to resume in {self.path} ({self.config.name} missing)"
        return (f"{self.path} never finished starting ({self.started.name} missing; nothing was trained): start it "
                f"again with orso-warp train --run-dir {self.path} and the flags you meant")

    def resume_hint(self, saved_steps: int) -> str:
        """What is kept after a stop or a failure, and the command that continues the run."""
        kept = "the start-up checkpoint" if saved_steps == 0 else f"the checkpoint after selection step {saved_steps - 1}"
        world = env_world_size()  # a resume under torchrun needs as many processes
        command = f"orso-warp train --resume {self.path}" if world <= 1 else (
            f"torchrun --nproc-per-node {world} [--nnodes ...] -m orso_warp.cli train --resume {self.path}")
        return f"{kept} is kept; resume with: {command}"

    def mark_started(self) -> None:
        """The last write of a start-up: from here on the folder holds a run."""
        atomic_write(self.started, lambda tmp: tmp.write_text(time.strftime("%Y-%m-%d %H:%M:%S\n")))

    def read_config(self) -> dict:
        """config.json as a dict (its schema is checked by ``OrsoConfig.from_dict``)."""
        if not self.config.is_file():
            raise RunFolderError(self._not_started())
        return self.read_json(self.config)

    @staticmethod
    def read_json(path: Path) -> dict:
        """A JSON object file of the folder (config.json, summary.json, ...); damage is named."""
        try:
            d = json.loads(Path(path).read_text())
        except json.JSONDecodeError as e:
            raise RunFolderError(f"{path} is not valid JSON (line {e.lineno}: {e.msg}): repair or restore "
                                 "it") from None
        if not isinstance(d, dict):
            raise RunFolderError(f"{path} does not hold a JSON object: repair or restore it")
        return d

    def read_history(self) -> list[dict]:
        """Every row of history.jsonl; a damaged line is an error naming it (later rows are never dropped
        silently). Only a last line without its newline -- a kill mid-write -- is left out."""
        if not self.history.is_file():
            return []
        lines = self.history.read_text().split("\n")
        rows = []
        for i, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as e:
                if i == len(lines):  # the write of this row was cut: the step never completed
                    break
                raise RunFolderError(f"{self.history} line {i} is damaged ({e.msg}): repair or delete that "
                                     "line (the other rows are kept), or restore the file") from None
        return rows

    def append_history(self, row: dict) -> None:
        try:
            with open(self.history, "a") as f:
                f.write(json.dumps(json_safe(row), default=_json_default) + "\n")
                f.flush()
                os.fsync(f.fileno())
        except OSError as e:
            raise write_error(self.history, e) from e

    def truncate_history(self, num_steps: int) -> list[dict]:
        """Keep the rows of the first ``num_steps`` selection steps (those the checkpoint covers)."""
        rows = [r for r in self.read_history() if r["step"] < num_steps]
        if len(rows) < num_steps:
            raise RunFolderError(f"{self.history} has {len(rows)} rows but {self.state} is after step "
                                 f"{num_steps - 1}: restore history.jsonl (the checkpoint alone cannot rebuild it)")
        data = "".join(json.dumps(r) + "\n" for r in rows).encode()
        atomic_write(self.history, lambda tmp: tmp.write_bytes(data))
        return rows

    def arm_checkpoint(self, arm: int, name: str) -> Path:
        return self.arms / f"{arm}_{name}.pt"
