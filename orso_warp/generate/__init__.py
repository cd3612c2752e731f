"""Reward candidate generation: parametric templates (no LLM) or an LLM, written as a candidate folder.

A candidate folder holds one ``<name>.py`` per candidate (the format of ``orso_warp.sandbox``:
``compute_reward(state) -> (reward (N,), {component: (N,)})``) and a ``candidates.json`` manifest.
The trainer loads every ``*.py`` in the folder whose name does not start with ``_``; generator logs
go to ``_llm_log/`` beside them so they are never loaded as candidates.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from orso_warp.generate.llm import LLMConfig
    from orso_warp.sandbox import ValidationResult

Validate = Callable[[dict[str, str]], dict[str, "ValidationResult"]]
"""Candidate name -> source in, name -> ValidationResult out (e.g. ``validate_rewards`` with recorded states)."""

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_\-]*")


@dataclass
class Candidate:
    """One reward candidate: its source and where it came from."""

    name: str
    """File stem, unique within a set; never starts with '_' (the loader skips those)."""
    code: str
    """Python source defining ``compute_reward`` (see ``orso_warp.sandbox``)."""
    params: dict[str, float] = field(default_factory=dict)
    """Parametric candidates: ``"block.param" -> value``; empty for LLM and file candidates."""
    origin: Literal["parametric", "llm", "file"] = "file"


def _finite_or_none(value: object) -> object:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def write_candidate_set(
    candidates: list[Candidate],
    out_dir: Path,
    validation: dict[str, ValidationResult] | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Write ``<name>.py`` per candidate plus ``candidates.json``; return the .py paths in order.

    An ``out_dir`` that already holds loadable ``*.py`` files is refused unless ``overwrite``, in
    which case those files are removed first (a stale candidate would silently join the set).
    """
    out_dir = Path(out_dir)
    names = [c.name for c in candidates]
    for name in names:
        if not _NAME.fullmatch(name):
            raise ValueError(f"candidate name {name!r} is not a plain file stem (letters, digits, _ and -)")
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate candidate names in {names}")
    out_dir.mkdir(parents=True, exist_ok=True)
    stale = sorted(p for p in out_dir.glob("*.py") if not p.name.startswith("_"))
    if stale and not overwrite:
        raise FileExistsError(
            f"{out_dir} already holds candidates ({', '.join(p.name for p in stale)}); pass overwrite"
        )
    for p in stale:
        p.unlink()
    paths, manifest = [], {}
    for c in candidates:
        path = out_dir / f"{c.name}.py"
        path.write_text(c.code if c.code.endswith("\n") else c.code + "\n")
        paths.append(path)
        result = (validation or {}).get(c.name)
        manifest[c.name] = {
            "file": path.name,
            "origin": c.origin,
            "params": c.params,
            "validation": {k: _finite_or_none(v) for k, v in asdict(result).items()} if result else None,
        }
    (out_dir / "candidates.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return paths


def generate_candidates(
    task: object,
    generator: Literal["parametric", "llm"],
    k: int,
    out_dir: Path,
    seed: int = 0,
    llm_cfg: LLMConfig | None = None,
    validate: Validate | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Generate ``k`` validated candidates for ``task`` and write them to ``out_dir`` (the CLI's body).

    ``validate`` is required for the LLM generator (its samples are untrusted) and optional for the
    parametric one (its templates are known good; when given, a failure there is a bug and raises).
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    out_dir = Path(out_dir)
    if generator == "parametric":
        from orso_warp.generate.parametric import ParametricGenerator

        candidates = ParametricGenerator(task, seed).sample(k)
        results = validate({c.name: c.code for c in candidates}) if validate else None
        bad = {n: r.reason for n, r in (results or {}).items() if not r.ok}
        if bad:
            raise RuntimeError(f"parametric candidates failed validation (a template bug): {bad}")
        return write_candidate_set(candidates, out_dir, results, overwrite)
    if generator == "llm":
        from orso_warp.generate.llm import LLMConfig, LLMGenerator

        if validate is None:
            raise ValueError("the llm generator needs a validate callable (LLM code is untrusted)")
        gen = LLMGenerator(task, llm_cfg or LLMConfig(), out_dir / "_llm_log", validate)
        result = gen.generate(k)
        if not result.candidates:
            raise RuntimeError(
                f"no LLM sample passed validation in {result.attempts} attempts; see {out_dir / '_llm_log'}"
            )
        return write_candidate_set(result.candidates, out_dir, result.validation, overwrite)
    raise ValueError(f"unknown generator {generator!r}; expected 'parametric' or 'llm'")
