"""Ant: make the ant run forward (+x) as fast as possible.

Task metric: mean speed toward a target 1000 m ahead, m/s (Eureka/ORSO's forward progress).
The episode fails when the torso drops below 0.3 m; time-out after 1000 steps (50 s).
"""

from pathlib import Path

from orso_warp.locomotion import LocomotionSpec, make_locomotion_task

TASK = make_locomotion_task(
    LocomotionSpec(
        name="ant",
        mjcf=Path(__file__).parent / "ant.xml",
        description="make the ant run forward as fast as possible",
        termination_height=0.3,
        action_scale=1.0,  # ctrlrange is [-1, 1], gear 150
        frame_skip=5,  # 0.01 s timestep -> 0.05 s control step
        nconmax=16,  # measured: at most 4 contacts in random rollouts; 9 if every leg and the torso touch
        njmax=96,  # 64 overflowed in a few trained ants at 32768 worlds (docs/benchmarks.md, 2026-12-15)
        n_iters=500,  # Isaac Lab trains its ant for 1000 iterations of 32 steps; ours, 500 of 24: docs/results.md
    )
)
