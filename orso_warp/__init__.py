"""orso-warp: online reward selection (ORSO) on MuJoCo Warp.

Where things are:
  sim.py            the batched MuJoCo Warp simulator (torch views, CUDA-graphed steps, masked reset)
  task.py           the task API and registry (tasks live in envs/<name>/task.py)
  env.py            the batched env (rsl-rl VecEnv contract, one reward function per slot block)
  locomotion.py     the run-forward recipe the ant and humanoid share
  manipulation.py   the in-hand reorientation recipe the two hands share (task_utils.py: shared helpers)
  gym_env.py        gymnasium entry points (orso_warp/Cartpole-v0, Ant-v0, Humanoid-v0)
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

import warp as wp

# Warp logs one line per loaded kernel module (hundreds for MuJoCo Warp); keep warnings only.
wp.config.quiet = True
wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)

from orso_warp.env import EnvConfig, OrsoEnv, RewardSlot, make_env  # noqa: E402
from orso_warp.task import Task, get_task, register_task, shipped_task_names  # noqa: E402

__all__ = ["EnvConfig", "OrsoEnv", "RewardSlot", "Task", "get_task", "make_env", "register_task", "shipped_task_names"]
__version__ = "0.1.0"

from orso_warp import gym_env  # noqa: E402,F401  (registers the gymnasium ids)
