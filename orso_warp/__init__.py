"""orso-warp: online reward selection (ORSO) on MuJoCo Warp.

Where things are:
  sim.py            the batched MuJoCo Warp simulator (torch views, CUDA-graphed steps, masked reset)
  task.py           the task API and registry (tasks live in envs/<name>/task.py)
  env.py            the batched env (rsl-rl VecEnv contract, one reward function per slot block)
  locomotion.py     the run-forward recipe the ant and humanoid share
  manipulation.py   the in-hand reorientation recipe the two hands share (task_utils.py: shared helpers)
  gym_env.py        gymnasium entry points (orso_warp/Cartpole-v0, ...; gym_ids.py: the ids)
  task_copy.py      a run folder's copy of a task file (record, export, --resume use it)
  candidates.py     reward candidates: loading, validation by rejection sampling, in-run guard
  sandbox/          untrusted reward code: AST allow-list, restricted namespace, private state copies,
                    per-call limits, method-table integrity, output contract, subprocess validation
  arms.py           the arm bank interface and the stock rsl-rl learners
  batched_bank.py   K PPO learners as one stacked computation (stacked_models, slot_storage, stacked_ppo)
  selectors/        D3RB, ED2RB, EXP3, UCB, ETC, epsilon-greedy, round-robin, naive
  orso.py           the ORSO loop; its parts: config, arm_set, slots, collector, utility, rounds, run_logger
  run_dir.py        the run folder: paths, atomic writes, history
  distributed.py    one run over several processes (torchrun): process group, rank-0 files, reductions
  mcap_log.py       episodes and the selection timeline as MCAP for Foxglove (mcap_read.py reads them)
  record.py         roll out an arm's policy and write MCAP episodes
  export.py         an arm's actor as ONNX / TorchScript, and play
  evaluation.py     the final evaluation of every live arm (the default best-arm rule)
  curves.py         every candidate's learning curve, measured once; replay.py: selectors replayed on them
  generate/         reward candidate generators (parametric, LLM)
  provenance.py     commit, versions, device and date beside every result; the lock's pins
  cli.py            the orso-warp command
"""

import ctypes
import importlib
import os
import sys

import warp as wp

from orso_warp.gym_ids import SHIPPED_GYM_IDS, register_gym_id

# Warp logs one line per loaded kernel module (hundreds for MuJoCo Warp); keep warnings only.
wp.config.quiet = True
wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)


def _has_cuda_driver() -> bool:
    """Whether the CUDA driver library loads (what Warp's native init tries on Linux)."""
    if not sys.platform.startswith("linux"):
        return True  # elsewhere: let Warp look for it itself
    for name in ("libcuda.so", "libcuda.so.1"):
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            pass
    return False


def _init_warp() -> None:
    """``wp.init()`` now, without the native library's "could not load the CUDA driver" line on a machine
    that has none (a supported set-up: the CPU presets). Warp prints it to the process's stderr (fd 2)
    from C, so that fd points at /dev/null for the call; Python-level errors still raise."""
    if _has_cuda_driver():
        wp.init()
        return
    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        wp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


_init_warp()
for _task in SHIPPED_GYM_IDS:  # gymnasium.make("orso_warp/Humanoid-v0") after `import orso_warp`
    register_gym_id(_task)

# The API, imported on first use: `orso-warp --help` (and anything that needs only part of the package)
# does not pay for torch, MuJoCo Warp and rsl-rl.
_LAZY = {"EnvConfig": "orso_warp.env", "OrsoEnv": "orso_warp.env", "RewardSlot": "orso_warp.env",
         "make_env": "orso_warp.env", "Task": "orso_warp.task", "get_task": "orso_warp.task",
         "register_task": "orso_warp.task", "shipped_task_names": "orso_warp.task"}
__all__ = ["EnvConfig", "OrsoEnv", "RewardSlot", "Task", "get_task", "make_env", "register_task", "shipped_task_names"]
__version__ = "0.1.0"


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'orso_warp' has no attribute {name!r}")
