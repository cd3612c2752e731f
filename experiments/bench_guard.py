"""Cost of the reward guard in the graphed env step: private state copies, output contract, flags.

Per task and batch size, the same env loop (``OrsoEnv.step`` with ``capture_env_step=True``, uniform
random actions, the human reward) is timed with the reward bound five ways:

- ``raw``: the compiled reward function itself, no guard (views of the live state; the old path).
- ``guard``: ``GuardedReward`` as training runs it: private copies (one ``torch.cat`` per dtype),
  output contract, device-side finiteness flags, component means.
- ``guard, no copy``: the guard with ``private_state`` replaced by a plain dict (unsafe; for the split).
- ``guard, clone each``: the guard with one ``clone`` per state tensor instead of the grouped copy.
- ``split x8``: eight guarded slots of N/8 worlds (ORSO's split mode), copies and all.

"copies" = (guard - guard, no copy) / guard: the share of the graphed step the private copies take
(goal: at most 5% at 4096 worlds). Steps are timed after a warm-up that includes the capture.

    python experiments/bench_guard.py                          # cartpole, ant, humanoid at 4096
    python experiments/bench_guard.py --tasks cartpole --worlds 1024 4096 8192 --steps 500
"""

from __future__ import annotations

import argparse
import functools
import time

import torch
import warp as wp
from bench_sim import timed_steps

from orso_warp.candidates import GuardedReward, load_candidate_file
from orso_warp.env import EnvConfig, OrsoEnv, RewardSlot
from orso_warp.sandbox import calls
from orso_warp.task import get_task


def step_ms(task, n: int, steps: int, warmup: int, device: str | None, binding: str, capture: bool) -> float:
    """Wall ms per env step with the human reward bound as ``binding``."""
    env = OrsoEnv(task, EnvConfig(num_envs=n, device=device, capture_env_step=capture))
    human = load_candidate_file(task.human_reward)
    if binding == "raw":
        slots = [RewardSlot(slice(0, n), human.fn, "human")]
    elif binding == "split x8":
        b = n // 8
        slots = [RewardSlot(slice(i * b, (i + 1) * b), GuardedReward(human, env.device), f"human{i}") for i in range(8)]
    else:
        slots = [RewardSlot(slice(0, n), GuardedReward(human, env.device), "human")]
    env.set_reward_slots(slots)
    wall, _ = timed_steps(env, steps, warmup)
    for s in slots:
        if isinstance(s.fn, GuardedReward) and s.fn.failure() is not None:
            raise RuntimeError(f"guard failed in the benchmark: {s.fn.failure()}")
    return 1e3 * wall / steps


def _timed(binding: str, *args) -> float:
    original = calls.private_state
    if binding == "guard, no copy":
        calls.private_state = lambda state, grouped=True: dict(state)
    elif binding == "guard, clone each":
        calls.private_state = functools.partial(original, grouped=False)
    try:
        return step_ms(*args[:5], "guard" if binding.startswith("guard") else binding, args[5])
    finally:
        calls.private_state = original


def main() -> None:
    # argparse, not tyro: this script also runs on the bare GPU image (torch + the simulator only).
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=["cartpole", "ant", "humanoid"])
    p.add_argument("--worlds", type=int, nargs="+", default=[4096])
    p.add_argument("--steps", type=int, default=300, help="control steps timed per measurement")
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--device", default=None)
    p.add_argument("--eager", action="store_true", help="capture_env_step=False (the eager torch step)")
    args = p.parse_args()
    dev = "cuda" if args.device is None and wp.get_cuda_device_count() > 0 else (args.device or "cpu")
    name = torch.cuda.get_device_name() if dev.startswith("cuda") else "CPU"
    print(f"device: {name}  date: {time.strftime('%Y-%m-%d')}  steps: {args.steps}  "
          f"step: {'eager' if args.eager else 'graphed'}")  # fmt: skip
    bindings = ["raw", "guard", "guard, no copy", "guard, clone each", "split x8"]
    print("| task | worlds | " + " | ".join(f"{b} ms" for b in bindings) + " | guard vs raw | copies |")
    print("|---|---|" + "---|" * (len(bindings) + 2))
    for task_name in args.tasks:
        task = get_task(task_name)
        for n in args.worlds:
            ms = {b: _timed(b, task, n, args.steps, args.warmup, dev, not args.eager) for b in bindings}
            overhead = ms["guard"] / ms["raw"] - 1
            copies = (ms["guard"] - ms["guard, no copy"]) / ms["guard"]
            cells = " | ".join(f"{ms[b]:.3f}" for b in bindings)
            print(f"| {task_name} | {n} | {cells} | {100 * overhead:+.1f}% | {100 * copies:.1f}% |", flush=True)


if __name__ == "__main__":
    main()
