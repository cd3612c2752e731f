"""Where one PPO iteration of the whole ORSO loop spends its time (issue 18): torch profiler, GPU.

    python experiments/profile_iteration.py --task humanoid --bank batched --mode single
    python experiments/profile_iteration.py --task humanoid --bank stock --mode split --k 8
    python experiments/profile_iteration.py --task humanoid --fused --timeline-only   # OrsoConfig.fused_rollout

The loop's parts are wrapped (from here, not in the library: the hot loop stays unannotated) in
``record_function`` ranges -- ``act`` (policy inference and sampling), ``env.step`` (physics, task,
reward, resets), ``process_env_step`` (storage), ``compute_returns`` (GAE), ``update`` (PPO epochs),
``host_stats`` (the one transfer per iteration) -- and one selection step is profiled after warm-up. With
``--fused`` (``fused_rollout``) a rollout step's act, env step, storage writes and sums are one range,
``env.step_fused``, and the returns ``compute_returns``.
First, without the profiler, CUDA events recorded around each range on the stream give the GPU
timeline of ``--iters`` selection steps: each range's share, and the rest of the timeline (the
collector's per-step sums, small copies, and the GPU idle while the host does Python between ranges).
Then, under the profiler, each range's wall time (CPU side, which includes waiting on the GPU where the
host syncs), the GPU kernel time attributed to it, and the top kernels; ``--trace FILE`` writes a
Chrome trace.
Then, as the reference of bench_train.py's ratio, the same number of env steps alone (uniform random
actions, no learner) under the profiler: the env's GPU time in the loop against alone tells whether the
whole loop's gap to the env loop is the learner's work or the physics under the policy's actions.
"""

from __future__ import annotations

import argparse
import functools
import time

import torch
from env_reference import record_rollout, replay_difference, time_replay  # experiments/ (this script's folder)
from torch.profiler import ProfilerActivity, profile, record_function

from orso_warp.config import OrsoConfig, PPOConfig
from orso_warp.orso import Orso


def wrap(obj, name: str, label: str) -> None:
    fn = getattr(obj, name)

    @functools.wraps(fn)
    def timed(*args, **kwargs):
        with record_function(label):
            return fn(*args, **kwargs)

    setattr(obj, name, timed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="humanoid")
    ap.add_argument("--num-envs", type=int, default=4096)
    ap.add_argument("--bank", default="batched", choices=("stock", "batched"))
    ap.add_argument("--mode", default="single", choices=("single", "split"))
    ap.add_argument("--k", type=int, default=8, help="split mode: blocks of the batch (the arms are the shipped set's candidates)")
    ap.add_argument("--baseline", default="none", choices=("none", "human"),
                    help="human: one learner on the human reward (bench_train.py's 'one learner' case)")
    ap.add_argument("--iters-per-step", type=int, default=1, help="PPO iterations per selection step (N)")
    ap.add_argument("--update-kernels", action="store_true",
                    help="also profile one update alone: its top kernels by GPU time")
    ap.add_argument("--warmup", type=int, default=3, help="selection steps before the profiled one")
    ap.add_argument("--precision", default="tf32", choices=("fp32", "tf32", "bf16"), help="OrsoConfig.learner_precision")
    ap.add_argument("--compile", action="store_true", help="OrsoConfig.learner_compile")
    ap.add_argument("--fused", action="store_true", help="OrsoConfig.fused_rollout")
    ap.add_argument("--reward-compile", action="store_true", help="OrsoConfig.reward_compile")
    ap.add_argument("--iters", type=int, default=3, help="selection steps on the CUDA-event timeline")
    ap.add_argument("--timeline-only", action="store_true", help="skip the torch-profiler sections")
    ap.add_argument("--trace", default=None)
    args = ap.parse_args()
    cfg = OrsoConfig(task=args.task, num_envs=args.num_envs, bank=args.bank, mode=args.mode,
                     num_blocks=args.k if args.mode == "split" else 8, n_iters=100, budget=100.0,
                     iters_per_step=args.iters_per_step, baseline=args.baseline,
                     record_episodes=0, eval_episodes=0, progress=False, ppo=PPOConfig(),
                     learner_precision=args.precision, learner_compile=args.compile,
                     fused_rollout=args.fused, reward_compile=args.reward_compile)
    run = Orso(cfg)
    run.log.iteration = lambda *a, **k: None  # TensorBoard I/O is not the loop's
    for _ in range(args.warmup):
        run.selection_step()
    T = cfg.ppo.num_steps_per_env
    head = (f"{args.task} {args.bank} {args.precision}{' compiled' if args.compile else ''}"
            f"{', compiled rewards' if args.reward_compile else ''}"
            f"{' fused' if args.fused else ''} {args.mode} K={run.K} "
            f"{args.num_envs} worlds on {torch.cuda.get_device_name()}")
    timeline = Timeline()
    rollout = (((run.env, "step_fused", "env.step_fused"), (run.bank, "end_fused_rollout", "compute_returns"))
               if args.fused else
               ((run.bank, "act", "act"), (run.env, "step", "env.step"),
                (run.bank, "process_env_step", "process_env_step"), (run.bank, "compute_returns", "compute_returns")))
    # (the loop starts the update and the host copies of its numbers, reading them after the next rollout's launch)
    targets = (*rollout, (run.bank, "start_update", "update"), (run.collector, "start_host_stats", "host_stats"))
    originals = [(obj, name, getattr(obj, name)) for obj, name, _ in targets]
    for obj, name, label in targets:
        timeline.wrap(obj, name, label)
    wall = timeline.run(run.selection_step, args.iters)
    its = args.iters * cfg.steps_per_selection
    timeline.report(f"{head}, N={cfg.steps_per_selection}, CUDA-event timeline of {args.iters} selection steps, "
                    f"no profiler: {wall * 1e3 / its:.1f} ms wall per iteration "
                    f"({cfg.num_envs * T * its / wall / 1e3:.0f} k env-steps/s)", its)
    for obj, name, fn in originals:
        setattr(obj, name, fn)
    alone = Timeline()
    alone.wrap(run.env, "step", "env.step")
    actions = torch.empty(run.env.num_envs, run.env.num_actions, device=run.device)
    draws = {"uniform": lambda: actions.uniform_(-1.0, 1.0), "normal": lambda: actions.normal_()}

    def env_alone(draw: str = "uniform") -> None:
        with torch.inference_mode():
            for _ in range(T):
                run.env.step(draws[draw]())

    for draw, what in (("uniform", "uniform random actions"), ("normal", "N(0, 1) actions (clamped by the env)")):
        wall = alone.run(functools.partial(env_alone, draw), args.iters)
        alone.report(f"the env alone, {T} steps of {what} x {args.iters}: "
                     f"{wall * 1e3 / args.iters:.1f} ms wall per {T} steps", args.iters)
    del run.env.step  # the wrapped step (an instance attribute) off again
    if not args.fused:  # the env alone on the loop's own actions from the same start state (env_reference.py)
        rec = record_rollout(run)
        rate = time_replay(run, rec, args.iters)
        print(f"\nthe env alone replaying one of the loop's rollouts ({T} steps) x {args.iters}: "
              f"{cfg.num_envs * T / rate * 1e3:.2f} ms of GPU timeline per {T} steps; its end state "
              f"{replay_difference(run, rec):.2g} (max |qpos| difference) from the loop's")
    if args.compile and run.bank.compile_errors():
        print("torch.compile fell back to eager:", run.bank.compile_errors())
    if args.update_kernels:
        update_kernels(run)
    if args.timeline_only:
        run.close()
        return

    for obj, name, label in targets:
        wrap(obj, name, label)
    torch.cuda.synchronize()
    t0 = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU, ProfilerActivity.CUDA]) as prof:
        run.selection_step()
        torch.cuda.synchronize()
    wall = time.perf_counter() - t0
    events = prof.key_averages()
    print(f"\n{head}, under the torch profiler: one iteration {wall * 1e3:.1f} ms "
          f"({cfg.num_envs * T / wall / 1e3:.0f} k env-steps/s)")
    print("| range | calls | wall ms (CPU side) | share | GPU ms |")
    print("|---|---|---|---|---|")
    for *_, label in targets:  # the ranges wrapped above, in the loop's order
        print_range(events, label, wall)
    print(events.table(sort_by="self_device_time_total", row_limit=15))
    if args.trace:
        prof.export_chrome_trace(args.trace)

    torch.cuda.synchronize()
    t0 = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU, ProfilerActivity.CUDA]) as prof:
        env_alone()  # through the wrapped step: its range is env.step
        torch.cuda.synchronize()
    wall = time.perf_counter() - t0
    print(f"\nthe env alone, {T} steps of uniform random actions (bench_train.py's reference): {wall * 1e3:.1f} ms")
    print("| range | calls | wall ms (CPU side) | share | GPU ms |")
    print("|---|---|---|---|---|")
    print_range(prof.key_averages(), "env.step", wall)
    run.close()


def update_kernels(run: Orso) -> None:
    """One rollout unprofiled, then its update alone under the profiler: the update's kernels by GPU time
    (replayed from its CUDA graph, the kernels are still traced one by one)."""
    bank, T = run.bank, run.cfg.ppo.num_steps_per_env
    slot_arm = run.slots.slot_arm
    run.obs = run.collector.rollout(bank, run.obs, slot_arm)
    torch.cuda.synchronize()
    with profile(activities=[ProfilerActivity.CUDA]) as prof:
        bank.update()
        torch.cuda.synchronize()
    events = [e for e in prof.key_averages() if e.self_device_time_total > 0]
    total = sum(e.self_device_time_total for e in events)
    print(f"\none update alone ({T} steps x {run.cfg.num_envs} worlds), under the profiler: {total / 1e3:.2f} ms of "
          f"kernels, {sum(e.count for e in events)} kernel launches")
    print("| kernel | calls | GPU ms | share |")
    print("|---|---|---|---|")
    for e in sorted(events, key=lambda e: -e.self_device_time_total)[:25]:
        print(f"| {e.key[:90]} | {e.count} | {e.self_device_time_total / 1e3:.3f} | "
              f"{e.self_device_time_total / total:.1%} |")


class Timeline:
    """CUDA events on the current stream before and after each wrapped call: the GPU timeline by range.

    An event records when the stream reaches it, so a range's span is its GPU work (plus any idle inside
    it, where the host launches slower than the GPU runs); the timeline's rest, ``other``, is the GPU work
    outside the ranges and the GPU idle between them (the host's Python between launches)."""

    def __init__(self):
        self.spans: list[tuple[str, torch.cuda.Event, torch.cuda.Event]] = []
        self.total = 0.0

    def wrap(self, obj, name: str, label: str) -> None:
        fn = getattr(obj, name)

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            start.record()
            out = fn(*args, **kwargs)
            end.record()
            self.spans.append((label, start, end))
            return out

        setattr(obj, name, timed)

    def run(self, fn, iters: int) -> float:
        """Wall seconds of ``iters`` calls of ``fn``; the stream's span from first to last event kept."""
        self.spans.clear()
        torch.cuda.synchronize()
        first, last = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
        t0 = time.perf_counter()
        first.record()
        for _ in range(iters):
            fn()
        last.record()
        torch.cuda.synchronize()
        self.total = first.elapsed_time(last)
        return time.perf_counter() - t0

    def report(self, title: str, iters: int) -> None:
        per: dict[str, list[float]] = {}
        for label, start, end in self.spans:
            per.setdefault(label, []).append(start.elapsed_time(end))
        print(f"\n{title}")
        print("| range | calls per iteration | GPU-timeline ms per iteration | share |")
        print("|---|---|---|---|")
        for label, ms in per.items():
            print(f"| {label} | {len(ms) / iters:g} | {sum(ms) / iters:.2f} | {sum(ms) / self.total:.1%} |")
        rest = self.total - sum(sum(ms) for ms in per.values())
        print(f"| other (work outside the ranges, GPU idle between them) | - | {rest / iters:.2f} | {rest / self.total:.1%} |")
        print(f"| all | - | {self.total / iters:.2f} | 100% |")


def print_range(events, label: str, wall: float) -> None:
    """One row: a range's CPU-side wall time and the GPU time of the kernels it launched."""
    # A range appears twice: its CPU-side event and its GPU-side span (the kernels it launched), whose
    # device time is the GPU ms (reading the first match alone gave ~0 GPU ms on 2026-12-19).
    same = [e for e in events if e.key == label]
    if not same:
        return
    cpu_ms = max(e.cpu_time_total for e in same) / 1e3
    gpu_ms = max(max(e.device_time_total, e.self_device_time_total) for e in same) / 1e3
    print(f"| {label} | {same[0].count} | {cpu_ms:.1f} | {cpu_ms / (wall * 1e3):.0%} | {gpu_ms:.1f} |")


if __name__ == "__main__":
    main()
