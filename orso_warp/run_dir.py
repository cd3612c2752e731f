"""The run folder: everything a run writes, and nothing it computed is lost on a kill.

    RUN_DIR/
      config.json          resolved configuration (what --resume rebuilds the run from)
      task/                a task given as a file: its copy (task_copy.py; record, export, --resume load it)
      candidates/          each candidate's code; validation.json with every rejection and its reason
      history.jsonl        one row per selection step (allocation, per-arm task metric, selector state)
      state.pt             resume checkpoint after the last completed selection step (written atomically)
      arms/<k>_<name>.pt   per-arm rsl-rl checkpoint (actor/critic/optimizer state dicts)
      tb/                  TensorBoard logs
      timeline.mcap        the selection as MCAP for Foxglove
      summary.json, plot.png
      provenance.json      commit, package versions, device and date the run started with
      run.log              the package's log, tracebacks included
      episodes/*.mcap      recorded episodes of the best arm
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch


def atomic_write(path: Path, write: Callable[[Path], None]) -> Path:
    """Run ``write(tmp)`` on a temporary file beside ``path``, fsync it, then rename it onto ``path``:
    readers only ever see whole files, and the previous file stays intact until the new one is complete.
    On any failure the temporary file is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_json(path: Path, obj: Any) -> Path:
    """``obj`` as indented JSON (non-finite floats as null, see ``json_safe``), written atomically."""
    data = json.dumps(json_safe(obj), indent=2, default=_json_default).encode()
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def atomic_torch_save(path: Path, obj: Any) -> Path:
    """``torch.save(obj)``, written atomically."""
    return atomic_write(path, lambda tmp: torch.save(obj, tmp))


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

    def create(self) -> RunDir:
        for p in (self.path, self.candidates, self.arms):
            p.mkdir(parents=True, exist_ok=True)
        return self

    def exists(self) -> bool:
        return self.config.is_file()

    def read_history(self) -> list[dict]:
        if not self.history.is_file():
            return []
        rows = []
        for line in self.history.read_text().splitlines():
            line = line.strip()
            if not line:
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut by a kill mid-write
                break
        return rows

    def append_history(self, row: dict) -> None:
        with open(self.history, "a") as f:
            f.write(json.dumps(json_safe(row), default=_json_default) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def truncate_history(self, num_steps: int) -> list[dict]:
        """Keep the rows of the first ``num_steps`` selection steps (those the checkpoint covers)."""
        rows = [r for r in self.read_history() if r["step"] < num_steps]
        data = "".join(json.dumps(r) + "\n" for r in rows).encode()
        atomic_write(self.history, lambda tmp: tmp.write_bytes(data))
        return rows

    def arm_checkpoint(self, arm: int, name: str) -> Path:
        return self.arms / f"{arm}_{name}.pt"
