"""Checked checkpoints: ``state.pt``, ``arms/<k>_<name>.pt`` and the best arms' copies.

A checkpoint stays a plain ``torch.save`` of a dict (an arm's is rsl-rl's own format, loadable by
rsl-rl), with one extra key, ``orso_checkpoint``: the format version and a SHA-256 of the content
(every tensor's dtype, shape and bytes, every other value's repr, in key order). ``load`` recomputes
it, so flipped bytes inside a tensor -- which ``torch.load`` reads without complaint -- are caught,
and any failure is one ``CheckpointError`` line naming the file and what to do.

Before saving, a tensor that is a slice or view of a larger storage is cloned (``compact``):
``torch.save`` writes a tensor's whole storage, so a slice of a stacked buffer would carry every
other arm's numbers too.
"""

from __future__ import annotations

import hashlib
import io
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from orso_warp.run_dir import RunFolderError, atomic_write

FORMAT_KEY = "orso_checkpoint"
FORMAT_VERSION = 1
"""Bumped when a checkpoint's content changes incompatibly; ``load`` refuses newer versions."""
RESTORE = "restore it from a copy or start a new run"


class CheckpointError(RunFolderError):
    """A checkpoint that cannot be used: missing, unreadable, damaged or of another format."""


def compact(obj: Any) -> Any:
    """``obj`` with every tensor that does not own its whole storage replaced by a clone of its own
    (containers rebuilt only where something changed, so module state dicts keep their metadata)."""
    if isinstance(obj, torch.Tensor):
        t = obj.detach()
        return t.clone() if t.untyped_storage().nbytes() > t.nbytes else t
    if isinstance(obj, Mapping):
        items = {k: compact(v) for k, v in obj.items()}
        if all(items[k] is obj[k] for k in obj):
            return obj
        out = type(obj)(items) if isinstance(obj, dict) else items
        if hasattr(obj, "_metadata"):  # nn.Module.state_dict's per-module versions
            out._metadata = obj._metadata  # type: ignore[attr-defined]
        return out
    if isinstance(obj, (list, tuple)):
        items = [compact(v) for v in obj]
        if all(a is b for a, b in zip(items, obj)):
            return obj
        return type(obj)(items) if isinstance(obj, list) or type(obj) is tuple else type(obj)(*items)
    return obj


def digest(obj: Any) -> str:
    """SHA-256 of a checkpoint's content, independent of how torch laid it out in the file."""
    h = hashlib.sha256()
    _feed(h, obj)
    return h.hexdigest()


def _feed(h, obj: Any) -> None:
    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy())
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        h.update(f"A{a.dtype}{a.shape}".encode())
        h.update(a.view(np.uint8).reshape(-1) if a.dtype != object else pickle.dumps(a))
    elif isinstance(obj, Mapping):
        h.update(f"D{len(obj)}".encode())
        for k in sorted(obj, key=repr):
            _feed(h, k)
            _feed(h, obj[k])
    elif isinstance(obj, (list, tuple)):
        h.update(f"L{type(obj).__name__}{len(obj)}".encode())
        for v in obj:
            _feed(h, v)
    elif obj is None or isinstance(obj, (bool, int, float, str, bytes, np.generic)):
        h.update(f"S{type(obj).__name__}:{obj!r};".encode())
    else:  # anything else a state dict holds (an enum, a small object): its pickle
        h.update(b"P" + pickle.dumps(obj))


def save(path: Path, obj: dict) -> Path:
    """Write ``obj`` compacted, with its format version and checksum, atomically (``atomic_write``).

    Serialised in memory first: a full disk is then the OSError of a plain write, with its cause,
    instead of a torch stream error that names neither."""
    obj = compact(obj)
    record = dict(obj) | {FORMAT_KEY: {"version": FORMAT_VERSION, "sha256": digest(obj)}}
    buf = io.BytesIO()
    torch.save(record, buf)
    data = buf.getbuffer()
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def load(path: Path, map_location: str | torch.device | None = None, weights_only: bool = False,
         remedy: str = RESTORE) -> dict:
    """The checkpoint at ``path``, verified; ``CheckpointError`` naming the file and ``remedy`` otherwise."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path} is missing: {remedy}")
    try:
        obj = torch.load(path, map_location=map_location, weights_only=weights_only)
    except Exception as e:  # EOFError, UnpicklingError, "failed finding central directory", ...
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{path} is damaged (unreadable: {reason}): {remedy}") from e
    meta = obj.pop(FORMAT_KEY, None) if isinstance(obj, dict) else None
    if not isinstance(meta, dict) or "sha256" not in meta:
        raise CheckpointError(f"{path} has no checksum (damaged, or not an orso-warp checkpoint): {remedy}")
    if meta.get("version", 0) > FORMAT_VERSION:
        raise CheckpointError(f"{path} is checkpoint format {meta.get('version')}, newer than this orso-warp "
                              f"reads ({FORMAT_VERSION}): use the orso-warp version that wrote it")
    if digest(obj) != meta["sha256"]:
        raise CheckpointError(f"{path} is damaged (checksum mismatch): {remedy}")
    return obj


__all__ = ["FORMAT_VERSION", "CheckpointError", "compact", "digest", "load", "save"]
