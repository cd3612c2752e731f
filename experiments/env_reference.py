"""The env loop alone on the whole loop's own trajectories: the reference that prices the learner alone.

An env step's physics cost depends on the actions: MuJoCo Warp's constraint solver iterates until every
world has converged, and contacts come and go with the motion, so uniform random actions (the reference
of ``bench_sim.py`` and of bench_train.py's first column) do not cost what the policy's actions cost
(an untrained Gaussian policy, std 1, drives a third of its actions into the [-1, 1] clamp; uniform ones
never go past it). To price the learner alone, ``record_rollout`` saves the env's state at the start of
one rollout of the whole loop and records that rollout's actions; ``time_replay`` then steps the env
alone from that state with those actions: the same physics as the loop did, without the learner.

The env's generator is restored too, so the auto-resets inside the rollout draw the loop's noise: on the
CPU the replay ends in the loop's end state bit for bit (tests/test_env_reference.py); on a GPU the order of
floating-point atomics in the physics may differ (``end_state`` holds the loop's end state to compare). The fused rollout (``fused_rollout``) steps the env
through ``step_fused``, whose actions never leave its graphs: it cannot be recorded here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch

from orso_warp.orso import Orso


@dataclass
class RolloutRecording:
    """The env's state before one rollout and the actions of that rollout's steps."""

    state: dict[str, torch.Tensor] = field(default_factory=dict)
    generator: torch.Tensor | None = None
    """The env generator's state at the start (the resets' noise)."""
    actions: list[torch.Tensor] = field(default_factory=list)
    end_state: dict[str, torch.Tensor] = field(default_factory=dict)
    """The env's state after the loop's rollout."""


def record_rollout(run: Orso) -> RolloutRecording:
    """Run one selection step of ``run``; return its first rollout's start state and actions."""
    if run.cfg.fused_rollout:
        raise ValueError("a fused rollout's actions stay inside its graphs (module docstring)")
    env, collector = run.env, run.collector
    rec = RolloutRecording()
    recording = False

    def step(actions: torch.Tensor):
        if recording:
            rec.actions.append(actions.clone())
        return type(env).step(env, actions)

    def rollout(bank, obs, slot_arm):
        nonlocal recording
        if rec.state:  # only the first rollout of the step
            return type(collector).rollout(collector, bank, obs, slot_arm)
        rec.state, rec.generator = env.get_state(), env.generator.get_state()
        recording = True
        try:
            return type(collector).rollout(collector, bank, obs, slot_arm)
        finally:
            recording = False
            rec.end_state = env.get_state()

    env.step, collector.rollout = step, rollout  # instance attributes shadow the methods for this step
    try:
        run.selection_step()
    finally:
        del env.step, collector.rollout
    return rec


def time_replay(run: Orso, rec: RolloutRecording, repeats: int) -> float:
    """Env-steps/s of the env alone replaying ``rec`` ``repeats`` times (each from its start state; the
    restore is outside the timing: CUDA events around the steps on a GPU, the wall clock on the CPU)."""
    env, cuda = run.env, run.device.type == "cuda"
    seconds = 0.0
    with torch.inference_mode():
        for i in range(repeats + 1):  # the first replay is a warm-up
            env.set_state(rec.state)
            env.generator.set_state(rec.generator)
            if cuda:
                start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
                start.record()
            else:
                t0 = time.perf_counter()
            for actions in rec.actions:
                env.step(actions)
            if cuda:
                end.record()
                end.synchronize()
                took = start.elapsed_time(end) / 1e3
            else:
                took = time.perf_counter() - t0
            seconds += took if i > 0 else 0.0
    run.obs = env.get_observations()  # the run goes on from where the replay left the worlds
    return env.num_envs * len(rec.actions) * repeats / seconds


def replay_difference(run: Orso, rec: RolloutRecording) -> float:
    """Largest |difference| of joint positions between the loop's end state and the env's after a replay."""
    now = run.env.get_state()
    return float((now["sim/qpos"] - rec.end_state["sim/qpos"]).abs().max())


__all__ = ["RolloutRecording", "record_rollout", "replay_difference", "time_replay"]
