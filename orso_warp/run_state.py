"""A run's checkpoint: what it holds, how it is written, and reading a run back to resume it.

``state.pt`` is the composition of the run's parts' ``state_dict``s (selector, arms, bank, rounds, the
worlds and random streams) and the config it was written with; each live arm also has its own rsl-rl
checkpoint. Every file is written atomically and checked (``checkpoint.py``), by rank 0 alone. To
resume, rank 0 reads the config (with the flags given to ``--resume`` applied where safe) and the
checked last checkpoint while it holds the folder (``run_dir.RunDir.claim``); under torchrun every rank
gets rank 0's reading, or its error (``distributed.from_rank0``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from orso_warp import checkpoint, distributed
from orso_warp.config import OrsoConfig, resumed_config, unsafe_changes
from orso_warp.rounds import arm_checkpoint
from orso_warp.run_dir import RunDir, RunLock, atomic_write_json, file_identity
from orso_warp.task_copy import run_config

if TYPE_CHECKING:
    from orso_warp.orso import Orso


def run_state_dict(run: Orso) -> dict:
    """Everything needed to continue after this step exactly as if never interrupted. Under torchrun:
    rank 0's, with every other rank's own part (``rank_state``) under "other_ranks"."""
    ranks = distributed.gather_to_rank0(rank_state(run))
    return {
        "step_index": run.step_index,
        "total_env_steps": run.total_env_steps,
        "wall_time": run.wall_time,
        "selector": run.selector.state_dict(),
        "arms": run.arms.state_dict(),
        "bank": [run.bank.arm_state_dict(k) for k in range(run.K)],
        **rank_state(run),
        "rounds": run.rounds.state_dict(),
        "world_size": run.world_size,
        "other_ranks": ranks[1:] if ranks else None,
        "config": run.cfg.to_dict(),  # what resume checks config.json against
    }


def rank_state(run: Orso) -> dict:
    """What differs between the ranks of a torchrun run: their worlds and random streams."""
    return {
        "env_state": {k: v.cpu() for k, v in run.env.get_state().items()},
        "env_generator": run.env.generator.get_state(),
        "slots": run.slots.state_dict(),
        "torch_rng": torch.get_rng_state(),
        "cuda_rng": torch.cuda.get_rng_state_all() if run.device.type == "cuda" else None,
    }


def load_run_state(run: Orso, state: dict) -> None:
    """Put a ``run_state_dict`` back (each rank takes its own worlds and streams)."""
    run.step_index = state["step_index"]
    run.total_env_steps = state["total_env_steps"]
    run.wall_time = state["wall_time"]
    run.selector.load_state_dict(state["selector"])
    run.arms.load_state_dict(state["arms"])
    for k, sd in enumerate(state["bank"]):
        run.bank.load_arm_state_dict(k, sd)
    own = state if distributed.rank() == 0 else state["other_ranks"][distributed.rank() - 1]
    run.env.set_state({k: v.to(run.device) for k, v in own["env_state"].items()})
    run.env.generator.set_state(own["env_generator"])
    run.slots.load_state_dict(own["slots"])
    torch.set_rng_state(own["torch_rng"])
    if own["cuda_rng"] is not None:
        torch.cuda.set_rng_state_all(own["cuda_rng"])
    run.obs = run.env.get_observations()
    run.rounds.load_state_dict(state["rounds"])
    run.log.resume(run.step_index)


def save_run(run: Orso) -> None:
    """state.pt, then the rsl-rl checkpoint of each live arm that learned since its last one (every
    file written atomically and checked: ``checkpoint.save``; rank 0 only)."""
    state = run_state_dict(run)  # every rank: it gathers their own parts
    if distributed.is_rank0():
        # A second signal can stop the process right after the rename, before saved_steps follows it:
        # Orso.kept_steps then tells the two apart by the file.
        run.saving = (run.step_index, file_identity(run.rd.state))
        checkpoint.save(run.rd.state, state)
    run.saved_steps = run.step_index  # only once state.pt holds it (a failed write keeps the last one)
    run.saving = None
    if distributed.is_rank0():
        for k in sorted(run.unsaved_arms - set(run.arms.unused())):
            checkpoint.save(arm_checkpoint(run.rd, k, run.arms.stats[k].name, run.round), run.arm_checkpoint(k))
    run.unsaved_arms.clear()


def read_for_resume(rd: RunDir, overrides: dict) -> tuple[OrsoConfig, dict, RunLock | None]:
    """The config and checkpoint to resume from, and the folder's lock (rank 0's; None on the others):
    the caller releases it if the run cannot be built."""
    held: list[RunLock] = []

    def read() -> tuple[OrsoConfig, dict]:
        lock = rd.claim("resume", new=False)
        try:
            cfg, state = resumed_config_and_state(rd, overrides)
        except BaseException:
            lock.release()
            raise
        held.append(lock)
        return cfg, state

    cfg, state = distributed.from_rank0(read)
    return cfg, state, (held[0] if held else None)


def resumed_config_and_state(rd: RunDir, overrides: dict) -> tuple[OrsoConfig, dict]:
    """The run's config with ``overrides`` applied where safe (``config.RESUME_SAFE``, else refused by
    name), and its checked last checkpoint; refused (by name) when config.json was changed in a way the
    checkpoint cannot follow."""
    saved = rd.read_config()
    stored = OrsoConfig.from_dict(run_config(rd.path, saved), rd.config)
    cfg = resumed_config(stored, overrides)
    state = checkpoint.load(rd.state)
    # The task is config.json's to say (a task file's run copy, task_copy.py), not the checkpoint's.
    changed = unsafe_changes(OrsoConfig.from_dict(state["config"] | {"task": cfg.task}, rd.state), cfg)
    if changed:
        key, (old, new) = next(iter(changed.items()))
        raise checkpoint.CheckpointError(
            f"{rd.config}: {key} is {new!r} but {rd.state} was written with {old!r}; a run cannot change "
            f"its {key}: restore config.json or start a new run")
    if cfg != stored:  # the next resume keeps what this one changed
        atomic_write_json(rd.config, cfg.to_dict() | {k: saved[k] for k in ("task", "task_copy") if k in saved})
    return cfg, state


def does_not_fit(rd: RunDir, e: Exception) -> checkpoint.CheckpointError:
    """A checkpoint that read fine but does not load into the run (a tensor of another size, a key
    missing) as one line naming it; a ``CheckpointError`` stays as it is."""
    if isinstance(e, checkpoint.CheckpointError):
        return e
    reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    return checkpoint.CheckpointError(f"{rd.state} does not fit this run ({type(e).__name__}: {reason}): "
                                      f"{checkpoint.RESTORE}")


__all__ = ["does_not_fit", "load_run_state", "rank_state", "read_for_resume", "resumed_config_and_state",
           "run_state_dict", "save_run"]
