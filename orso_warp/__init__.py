"""orso-warp: online reward selection (ORSO) on MuJoCo Warp.

Where things are:
  sim.py          the batched MuJoCo Warp simulator (torch views, CUDA-graphed steps, masked reset)
  task.py         the task API and registry (tasks live in envs/<name>/task.py)
  env.py          the batched env (rsl-rl VecEnv contract, one reward function per slot block)
  gym_env.py      gymnasium entry points (orso_warp/Cartpole-v0, Ant-v0, Humanoid-v0)
  candidates.py   reward candidates: loading, validation by rejection sampling, in-run guard
  sandbox.py      untrusted reward code: AST allow-list, restricted namespace, subprocess validation
  arms.py         the arm bank interface and the stock rsl-rl learners
  batched_bank.py K PPO learners as one stacked computation
  selectors/      D3RB, ED2RB, EXP3, UCB, ETC, epsilon-greedy, round-robin, naive
  orso.py         the ORSO loop: budget, selection steps, slot allocation, utilities, resume
  run_dir.py      the run folder: config, history, checkpoints, summary, plot
  mcap_log.py     episodes and the selection timeline as MCAP for Foxglove
  record.py       roll out an arm's policy and write MCAP episodes
  generate/       reward candidate generators (parametric, LLM)
  cli.py          the orso-warp command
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
