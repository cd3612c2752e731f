"""One ORSO run over several processes (GPUs, machines) through torch.distributed, launched by torchrun.

    torchrun --nproc-per-node G -m orso_warp.cli train --task ant ...

Each process (rank) simulates its own ``num_envs`` worlds on its own device (``cuda:LOCAL_RANK``,
NCCL; the CPU, gloo) and holds all K arms. Without torchrun's variables (``WORLD_SIZE`` unset or 1)
every helper here is a no-op and a run is exactly the one-process run. What is shared, and how:

- **Parameters** are identical on every rank: broadcast from rank 0 when a learner is built, then
  every update applies the same averaged gradients (rsl-rl 6.1's multi-GPU PPO for the stock bank:
  ``multi_gpu`` config, ``broadcast_parameters``, ``reduce_parameters``, the KL mean reduced and the
  adaptive learning rate broadcast from rank 0; ``average_`` on the stacked gradient and KL for the
  batched bank). Observation normalisers merge every rank's rollout moments (rsl-rl's
  ``EmpiricalNormalization`` does it itself once a process group exists; ``merge_moments`` for the
  stacked bank, the same formula). Advantages are normalised per rank, as in rsl-rl's multi-GPU PPO.
- **An iteration** is one rollout on every rank's worlds and one update: a step's env steps and the
  budget count ``world_size x num_envs`` worlds; the budget in PPO iterations is unchanged.
- **Utilities** are task metrics of every rank's episodes: the collector's per-arm sums are summed
  over ranks each iteration (``all_reduce_sum_``), so every rank computes bit-identical utilities and
  the same selector decision; ``same_on_every_rank`` checks each step's allocation against rank 0's.
- **split mode**: every rank applies the step's allocation to its own worlds, so arm k holds the same
  slot block on every rank and an arm spans all ranks. Every arm with slots is then on every rank with
  the same slot count, and a plain all-reduce over all ranks is the right reduction for each arm (the
  batched bank's stacked (K, P) gradient included); no subgroups, no per-rank placement. The selector
  still hands out ``num_blocks`` blocks per step (each a block of every rank's batch).
- **single mode**: every rank parks and restores its own worlds on switches (``slots.py``).
- **The run folder** is rank 0's alone: it validates the candidates, reads and writes every file
  (config, history, TensorBoard, checkpoints, MCAP, run.log). The other ranks get the candidates' code
  and, on ``--resume``, the checkpoint by broadcast, so several machines need no shared filesystem.
  Each rank's own state (sim state, parked worlds, random generators) is gathered into rank 0's
  ``state.pt``; ``state.pt`` records the world size, and a resume with another one is refused.
- **Failures**: an exception on one rank ends that process; torchrun then stops the others (a peer's
  collective fails or the agent terminates it) and reports the first failing rank. Files are written
  atomically (``run_dir.atomic_write``), so the last checkpoint stays whole.

- **The final evaluation** plays ``eval_episodes`` episodes per arm on every rank (its own seed) and
  reduces the sums: world_size x eval_episodes episodes in all. Losses and reward components in
  history and TensorBoard are rank 0's own (they steer nothing).
- **Not yet**: ``--generator`` (new candidate sets within a run); the batched bank's update is not
  CUDA-graphed under torchrun (it holds collectives); act/step/returns still are.

Seeds: rank 0 keeps a one-process run's (``cfg.seed``); rank r seeds its worlds and, once the learners
are built from rank 0's weights, its random streams (action noise, minibatches) with ``rank_seed``,
``seed + 1000 * r``.
"""

from __future__ import annotations

import atexit
import datetime
import os
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

import torch
import torch.distributed as dist

from orso_warp.config import env_world_size

T = TypeVar("T")

SAME_WORLDS_ENV = "ORSO_WARP_SAME_WORLDS_ON_EVERY_RANK"
"""Test hook: when "1", every rank seeds its worlds and random streams like rank 0, so a G-process run
is G copies of one rank's data and must reproduce the one-process run (tests/test_distributed.py)."""
_RANK_SEED_STRIDE = 1000
_CPU = torch.device("cpu")


def init_from_env(timeout_s: float = 1800.0) -> bool:
    """Join the process group torchrun describes (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR/PORT);
    True when distributed. Idempotent; a no-op without torchrun. CPU tensors go through gloo, CUDA
    tensors through NCCL (one backend per device type), and rank r uses ``cuda:LOCAL_RANK``."""
    if dist.is_initialized():
        return True
    if env_world_size() <= 1:
        return False
    backend = "gloo"
    if torch.cuda.is_available():
        torch.cuda.set_device(local_rank())
        backend = "cpu:gloo,cuda:nccl"
    dist.init_process_group(backend, timeout=datetime.timedelta(seconds=timeout_s))
    atexit.register(shutdown)
    return True


def shutdown() -> None:
    if dist.is_initialized():
        dist.destroy_process_group()


def is_distributed() -> bool:
    return dist.is_initialized() and dist.get_world_size() > 1


def rank() -> int:
    return dist.get_rank() if dist.is_initialized() else 0


def world_size() -> int:
    return dist.get_world_size() if dist.is_initialized() else 1


def local_rank() -> int:
    return int(os.environ.get("LOCAL_RANK", "0"))


def is_rank0() -> bool:
    return rank() == 0


def local_device(device: str | None) -> str | None:
    """This rank's device for a configured one: any CUDA device becomes ``cuda:LOCAL_RANK`` (one GPU
    per process, as rsl-rl's runner expects); None picks it when CUDA is present."""
    if not is_distributed():
        return device
    if device is None:
        return f"cuda:{local_rank()}" if torch.cuda.is_available() else "cpu"
    return f"cuda:{local_rank()}" if device.startswith("cuda") else device


def rank_seed(seed: int) -> int:
    """The seed of this rank's worlds and random streams (rank 0: ``seed`` itself)."""
    if os.environ.get(SAME_WORLDS_ENV) == "1":
        return seed
    return seed + _RANK_SEED_STRIDE * rank()


def seed_rank_streams(seed: int) -> None:
    """After the learners are built: rank 0 keeps its random streams (a one-process run's), rank r > 0
    seeds its own with ``rank_seed(seed)`` (with the same-worlds test hook: takes rank 0's state)."""
    if not is_distributed():
        return
    state = broadcast_object(torch.get_rng_state())
    if rank() == 0:
        return
    if os.environ.get(SAME_WORLDS_ENV) == "1":
        torch.set_rng_state(state)
    else:
        torch.manual_seed(rank_seed(seed))


def rsl_rl_multi_gpu_cfg() -> dict | None:
    """rsl-rl 6.1's ``multi_gpu`` train-config entry (as its runner's ``_configure_multi_gpu`` makes it)."""
    if not is_distributed():
        return None
    return {"global_rank": rank(), "local_rank": local_rank(), "world_size": world_size()}


def require_world_size(saved: int | None, run_dir: object) -> None:
    """A checkpoint holds each rank's own worlds and random streams: it goes on with as many processes
    only (None: no checkpoint yet, any world size)."""
    if saved is not None and saved != world_size():
        raise ValueError(f"{run_dir} was checkpointed by {saved} process(es): resume it with as many (torchrun "
                         f"--nproc-per-node, --nnodes), not {world_size()}")


# -- objects --------------------------------------------------------------------------------------------
def broadcast_object(obj: T, src: int = 0) -> T:
    """``obj`` of rank ``src`` on every rank (pickled, through the CPU backend)."""
    if not is_distributed():
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=src, device=_CPU)
    return box[0]


def from_rank0(fn: Callable[[], T]) -> T:
    """``fn()`` run on rank 0 alone; its result, or the exception it raised, on every rank. What only
    rank 0 may do (read or write the run folder) so that every rank goes on, or fails, alike."""
    if not is_distributed():
        return fn()
    result: tuple[str, Any] = ("ok", None)
    if is_rank0():
        try:
            result = ("ok", fn())
        except Exception as e:  # noqa: BLE001 - re-raised below, on every rank
            result = ("error", e)
    status, value = broadcast_object(result)
    if status == "error":
        raise value
    return value


def gather_to_rank0(obj: T) -> list[T] | None:
    """Every rank's ``obj``, in rank order, on rank 0 (None on the others)."""
    if not is_distributed():
        return [obj]
    out: list[Any] | None = [None] * world_size() if is_rank0() else None
    dist.gather_object(obj, out, dst=0)
    return out


def all_gather_object(obj: T) -> list[T]:
    """Every rank's ``obj``, in rank order, on every rank."""
    if not is_distributed():
        return [obj]
    out: list[Any] = [None] * world_size()
    dist.all_gather_object(out, obj)
    return out


def same_on_every_rank(obj: T, what: str) -> T:
    """Rank 0's ``obj``; raises on a rank whose own differs (the ranks' decisions must agree)."""
    if not is_distributed():
        return obj
    ref = broadcast_object(obj)
    if repr(ref) != repr(obj):
        raise RuntimeError(f"rank {rank()} disagrees with rank 0 on the {what}: {obj!r} vs {ref!r}")
    return ref


def barrier() -> None:
    if is_distributed():
        dist.barrier()


def any_rank(flag: bool) -> bool:
    """True on every rank when it is True on some rank (a stop or a failure every rank must act on)."""
    if not is_distributed():
        return flag
    t = torch.tensor([int(flag)])
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item())


# -- tensors --------------------------------------------------------------------------------------------
def all_reduce_sum_(t: torch.Tensor) -> torch.Tensor:
    """``t`` summed over ranks, in place (every rank gets the same bits)."""
    if is_distributed():
        dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t


def average_(t: torch.Tensor) -> torch.Tensor:
    """``t`` averaged over ranks, in place (gradients, KL means)."""
    if is_distributed():
        dist.all_reduce(t, op=dist.ReduceOp.SUM)
        t /= world_size()
    return t


@torch.no_grad()
def broadcast_tensors_(tensors: Iterable[torch.Tensor], src: int = 0) -> None:
    """Overwrite each tensor by rank ``src``'s (parameters and buffers of a fresh learner)."""
    if is_distributed():
        for t in tensors:
            dist.broadcast(t, src=src)


def merge_moments(count: torch.Tensor, mean: torch.Tensor, var: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Per-rank sample counts (K,), means (K, D) and biased variances (K, D) of K batches, merged into
    those of the union of every rank's batches (rsl-rl 6.1 ``EmpiricalNormalization.update``'s merge).
    Written with each rank's weight n_r / n, so G identical batches merge to exactly that batch."""
    if not is_distributed():
        return count, mean, var
    total = all_reduce_sum_(count.clone())
    w = (count.to(mean.dtype) / total.clamp(min=1).to(mean.dtype))[:, None]
    mean_all = all_reduce_sum_(w * mean)
    var_all = all_reduce_sum_(w * (var + (mean - mean_all).square()))
    return total, mean_all, var_all


__all__ = [
    "SAME_WORLDS_ENV", "all_gather_object", "barrier", "all_reduce_sum_", "any_rank", "average_", "broadcast_object",
    "broadcast_tensors_", "env_world_size", "from_rank0", "gather_to_rank0", "init_from_env", "is_distributed",
    "is_rank0", "local_device", "local_rank", "merge_moments", "rank", "rank_seed", "require_world_size", "rsl_rl_multi_gpu_cfg",
    "same_on_every_rank", "seed_rank_streams", "shutdown", "world_size",
]
