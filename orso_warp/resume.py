"""Reading a run to resume it: its config, with the flags given to ``--resume`` applied where safe, and
its checked last checkpoint. Rank 0 reads them while it holds the folder (``run_dir.RunDir.claim``);
under torchrun every rank gets rank 0's reading, or its error (``distributed.from_rank0``)."""

from __future__ import annotations

from orso_warp import checkpoint, distributed
from orso_warp.config import OrsoConfig, resumed_config, unsafe_changes
from orso_warp.run_dir import RunDir, RunLock, atomic_write_json
from orso_warp.task_copy import run_config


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


__all__ = ["does_not_fit", "read_for_resume", "resumed_config_and_state"]
