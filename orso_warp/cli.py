"""The ``orso-warp`` command: train, record, export, play, generate, tasks. Flags come from the dataclasses (tyro)."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import tyro

# Only the flag dataclasses at import (config.py: no torch), so `--help` and a bad flag answer at once;
# each command imports what it runs.
from orso_warp.config import CurvesConfig, LLMConfig, OrsoConfig, env_world_size

if TYPE_CHECKING:
    from orso_warp.run_dir import RunDir

log = logging.getLogger("orso_warp")

CPU_PRESETS: dict[str, dict[str, float | int]] = {
    # A smoke test: every part of a run (validation, selection, evaluation, recording) in a few minutes on
    # two cores. Each candidate gets a few PPO iterations: nothing learns and the pick is noise.
    "cpu-smoke": {"num_envs": 64, "n_iters": 20, "budget": 1.0, "validation_envs": 8, "validation_steps": 20},
    # Enough training to tell good candidates from bad ones on two cores: cartpole's shipped set in under
    # 5 minutes, 65% of D3RB's pulls on its three good candidates and one of them picked. A budget of 8:
    # with 2, D3RB's test that doubles a lagging arm's d never fires in 50 steps and its pulls stay a round
    # robin (docs/benchmarks.md has both).
    "cpu-learn": {"num_envs": 64, "n_iters": 100, "budget": 8.0, "iters_per_step": 4, "validation_envs": 8,
                  "validation_steps": 20},
}
"""Presets for machines without CUDA; each replaces only the values the user did not give (``apply_preset``)."""


@dataclass
class Train(OrsoConfig):
    """Run ORSO: train one PPO policy per reward candidate and select among them online."""

    resume: str | None = None
    """Continue the run in this folder from its last completed selection step. Flags given with it change
    the run where that is safe (a larger budget, progress, stop-after-s, ...) and are refused otherwise."""
    preset: Literal["auto", "gpu", "cpu-smoke", "cpu-learn"] = "auto"
    """auto: cpu-smoke when no CUDA device is found. cpu-smoke: a smoke test of the whole run in minutes (too
    short for anything to learn); cpu-learn: enough to separate good from bad candidates on two cores (cartpole:
    about 5 min). Flags you pass still win."""


@dataclass
class Record:
    """Roll out an arm's policy deterministically and write one MCAP file per episode (for Foxglove)."""

    run_dir: tyro.conf.Positional[str]
    arm: str = "best"
    """best (from summary.json: the best over every candidate set) or an arm index."""
    episodes: int = 1
    device: str | None = None
    round: int | None = None
    """With --arm ID: the candidate set the arm belongs to (--generator runs; default: the last one)."""
    overwrite: bool = False
    """Replace episode files that exist already (the end of train records the best arm's first episode)."""


@dataclass
class Export:
    """Write an arm's actor (mean action, observation normaliser inside) as ONNX/TorchScript to RUN_DIR/export/."""

    run_dir: tyro.conf.Positional[str]
    arm: str = "best"
    """best (from summary.json: the best over every candidate set) or an arm index."""
    format: Literal["onnx", "torchscript", "both"] = "both"
    """<arm>.onnx, <arm>.pt (TorchScript) or both; <arm>.json beside them says what they are."""
    round: int | None = None
    """With --arm ID: the candidate set the arm belongs to (--generator runs; default: the last one)."""


@dataclass
class Play:
    """Roll an exported policy out in its task (one world per episode) and print the task metric per episode."""

    source: tyro.conf.Positional[str]
    """An exported .pt/.onnx file (with its .json), or a run folder: its best arm's export (made if missing)."""
    episodes: int = 1
    record: bool = False
    """Also write the episodes as MCAP (as ``record`` does; files named play_<arm>_ep<i>.mcap)."""
    device: str | None = None
    seed: int = 0
    """Env seed; 0 plays the episodes ``orso-warp record`` writes (same seed, same episode count)."""


@dataclass
class Generate:
    """Write a reward candidate set (parametric sampler or an LLM) that ``train --candidates`` accepts."""

    task: str = "humanoid"
    generator: Literal["parametric", "llm"] = "parametric"
    k: Annotated[int, tyro.conf.arg(aliases=["-k"])] = 16
    out: str = "rewards/generated"
    seed: int = 0
    llm: LLMConfig = dataclasses.field(default_factory=LLMConfig)
    """--generator llm: the OpenAI-compatible endpoint (OpenAI, vLLM, Ollama, ...) and its settings."""


@dataclass
class Curves(CurvesConfig):
    """Measure every candidate's learning curve (all trained at once, num_envs worlds each) for offline
    selector replays; the result is a small JSON (see orso_warp/curves.py)."""

    resume: str | None = None
    """Continue the measurement in this run folder (after a stop at --stop-after-s or a kill)."""


@dataclass
class Tasks:
    """List the tasks and each one's documented reward state."""

    name: str | None = None


def _has_cuda() -> bool:
    import warp as wp

    return wp.get_cuda_device_count() > 0


def flags_given(argv: list[str]) -> set[str]:
    """The config fields named on the command line (``--budget 5``, ``--ppo.hidden-dims ...`` names ``ppo``,
    ``--no-progress`` names ``progress``): a flag given with its default value is still the user's choice,
    which a preset must not replace."""
    keys = [a[2:].split("=")[0].replace("-", "_").split(".")[0] for a in argv if a.startswith("--")]
    return set(keys) | {k.removeprefix("no_") for k in keys}


def user_set(cmd: Train, given: set[str] | None) -> set[str]:
    """The run's config fields the user chose: those named on the command line, else (``given`` None, a
    call from Python) those not at their defaults."""
    defaults = OrsoConfig()
    names = {f.name for f in dataclasses.fields(OrsoConfig)}
    if given is not None:
        return names & given
    return {n for n in names if getattr(cmd, n) != getattr(defaults, n)}


def apply_preset(cfg: Train, given: set[str] | None = None) -> Train:
    """A CPU preset replaces only values the user did not give (``given``: the flags on the command line;
    None: those still at their defaults), and says which and what it is for."""
    name = cfg.preset
    if name == "gpu" or (name == "auto" and _has_cuda()):
        return cfg
    name = "cpu-smoke" if name == "auto" else name
    chosen = user_set(cfg, given)
    changed = {}
    for key, value in CPU_PRESETS[name].items():
        if key not in chosen:
            setattr(cfg, key, value)
            changed[key] = value
    if cfg.device is None:
        cfg.device = "cpu"
    why = ("a SMOKE TEST: too little training for any candidate to learn, so the pick is noise; "
           "--preset cpu-learn separates candidates (about 5 min on 2 cores)") if name == "cpu-smoke" else \
        "enough training to separate good from bad candidates (cartpole: about 5 min on 2 cores)"
    print(f"[orso] {'no CUDA device: ' if cfg.preset == 'auto' else ''}preset {name} on the CPU {changed}: {why}. "
          "Pass --preset gpu (or explicit flags) to override.", file=sys.stderr)
    return cfg


def run_train(cmd: Train, given: set[str] | None = None) -> dict:
    """``given``: the flags named on the command line (``flags_given``); None: those not at their defaults."""
    from orso_warp import distributed
    from orso_warp.orso import Orso
    from orso_warp.run_dir import json_safe
    from orso_warp.stop import StopSignals

    distributed.init_from_env()  # under torchrun: join the other processes (a no-op otherwise)
    if not distributed.is_rank0():  # one copy of the INFO lines: rank 0's
        logging.getLogger("orso_warp").setLevel(logging.WARNING)
    if cmd.resume:  # the flags given with it are applied where safe, else refused
        run = Orso.resume(cmd.resume, **{name: getattr(cmd, name) for name in user_set(cmd, given)})
    else:
        cmd = apply_preset(cmd, given)
        fields = {f.name for f in dataclasses.fields(OrsoConfig)}
        cfg = OrsoConfig(**{k: getattr(cmd, k) for k in fields})
        run = Orso(cfg)
    if distributed.is_rank0():
        ranks = f"  processes: {run.world_size}" if run.world_size > 1 else ""
        print(f"[orso] run folder: {run.rd.path}  device: {run.device}{ranks}  arms: {run.K} "
              f"({', '.join(c.name for c in run.candidates)})", file=sys.stderr)
    try:
        summary = run.run(StopSignals())
    except Exception as e:  # its traceback is in RUN_DIR/run.log (Orso logs it)
        raise TrainingFailed(run.rd, run.saved_steps, e) from e
    if "message" in summary:  # stopped by SIGINT/SIGTERM: one line, the shell's exit status of that signal
        if distributed.is_rank0():
            print(f"orso-warp: {summary['message']}", file=sys.stderr)
        raise SystemExit(128 + getattr(signal, summary["stopped"]))
    if distributed.is_rank0():
        print(json.dumps(json_safe(summary), indent=2, default=str))  # as summary.json: NaN -> null
    return summary


def run_record(cmd: Record) -> list[Path]:
    from orso_warp.record import record_run_dir

    paths = record_run_dir(cmd.run_dir, cmd.arm, cmd.episodes, cmd.device, cmd.round, cmd.overwrite)
    for p in paths:
        print(p)
    return paths


def run_export(cmd: Export) -> dict[str, Path]:
    from orso_warp.export import export_run

    paths = export_run(cmd.run_dir, cmd.arm, cmd.format, cmd.round)
    for p in paths.values():
        print(p)
    return paths


def run_play(cmd: Play) -> dict:
    from orso_warp.export import play

    result = play(cmd.source, cmd.episodes, cmd.device, cmd.seed, cmd.record)
    print(f"[play] {result['file']} on {result['task']}: {result['metric']}", file=sys.stderr)
    for i, (m, n) in enumerate(zip(result["metrics"], result["lengths"])):
        print(f"episode {i}: {m:.6g} ({n} steps)")
    for p in result.get("episodes_mcap", []):
        print(p)
    return result


def run_generate(cmd: Generate) -> list[Path]:
    from orso_warp.candidates import validator_for
    from orso_warp.generate import generate_candidates
    from orso_warp.task import get_task

    task = get_task(cmd.task)
    out = Path(cmd.out)
    validate = validator_for(task, out / "_validation")
    paths = generate_candidates(task, cmd.generator, cmd.k, out, cmd.seed, cmd.llm if cmd.generator == "llm" else None,
                                validate)
    print(f"wrote {len(paths)} candidates to {out}")
    return paths


def run_curves(cmd: Curves) -> dict:
    from orso_warp.curves import groups_of, measure_curves

    fields = {f.name for f in dataclasses.fields(CurvesConfig)}
    record = measure_curves(CurvesConfig(**{k: getattr(cmd, k) for k in fields}), resume=cmd.resume)
    unfinished = not all(g["complete"] for g in groups_of(record))
    missing = len(record.get("set", record["curves"])) - len(record["curves"])
    print(f"{len(record['curves'])} curves, {record['iterations_done']}/{record['n_iters']} iterations"
          + (" (incomplete: run the same command again to continue)" if unfinished else "")
          + (f" ({missing} candidates to go: run again for the next group, with a new --run-dir or none)"
             if missing and not unfinished else ""))
    return record


def run_tasks(cmd: Tasks) -> None:
    from orso_warp.task import get_task, shipped_task_names

    names = [cmd.name] if cmd.name else shipped_task_names()
    for name in names:
        t = get_task(name)
        print(f"## {t.name}: {t.description}\n\ntask metric: {t.metric_doc}\n\n{t.reward_state_markdown()}\n")


class TrainingFailed(Exception):
    """An error inside the training loop (not bad input): where its traceback is and how to go on."""

    def __init__(self, rd: RunDir, saved_steps: int, error: Exception):
        from orso_warp import distributed

        where = rd.log if distributed.is_rank0() else "above, on this rank's stderr"
        peers = ("\n  under torchrun the first failing rank is the one torchrun's report names (the others then "
                 "fail in their next collective)") if distributed.is_distributed() else ""
        super().__init__(f"training failed in selection step {saved_steps}: {type(error).__name__}: {error}\n"
                         f"  traceback: {where} (or run again with --debug)\n"
                         f"  {rd.resume_hint(saved_steps)}{peers}")


INPUT_ERRORS = (OSError, ValueError, KeyError)
"""Bad input (a missing file, a malformed candidate or task, a bad config value, a damaged or busy run
folder) or a file that cannot be written: one clear line."""


def main(argv: list[str] | None = None) -> None:
    """``orso-warp [--debug] COMMAND ...``; ``--debug`` lets an error end in its full traceback."""
    logging.basicConfig(level=logging.INFO, format="[%(name)s] %(levelname)s %(message)s")
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    cmd = tyro.extras.subcommand_cli_from_dict(
        {"train": Train, "record": Record, "export": Export, "play": Play, "generate": Generate, "curves": Curves,
         "tasks": Tasks},
        args=argv,
        prog="orso-warp",
        description="ORSO on MuJoCo Warp. Add --debug before the command to see an error's full traceback.",
    )
    try:
        if isinstance(cmd, Train):
            run_train(cmd, flags_given(argv))
            return
        {Record: run_record, Export: run_export, Play: run_play, Generate: run_generate,
         Curves: run_curves, Tasks: run_tasks}[type(cmd)](cmd)
    except KeyboardInterrupt:  # outside the training loop (which stops cleanly by itself): no traceback
        print("orso-warp: interrupted", file=sys.stderr)
        raise SystemExit(130) from None
    except (TrainingFailed, *INPUT_ERRORS) as e:
        if debug:  # the error itself, with its full traceback
            raise (e.__cause__ if isinstance(e, TrainingFailed) else e) from None
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        world = env_world_size()
        where = f" (rank {os.environ.get('RANK', '?')} of {world})" if world > 1 else ""
        print(f"orso-warp: error{where}: {msg}", file=sys.stderr)
        raise SystemExit(1 if isinstance(e, TrainingFailed) else 2) from None


if __name__ == "__main__":
    main()
