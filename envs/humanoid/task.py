"""Humanoid: make the humanoid run forward (+x) as fast as possible.

Task metric: mean speed toward a target 1000 m ahead, m/s (Eureka/ORSO's forward progress).
The episode fails when the torso drops below 1.0 m (gymnasium's healthy height); time-out after
1000 steps (15 s).
"""

from pathlib import Path

from orso_warp.locomotion import LocomotionSpec, make_locomotion_task

TASK = make_locomotion_task(
    LocomotionSpec(
        name="humanoid",
        mjcf=Path(__file__).parent / "humanoid.xml",
        description="make the humanoid run as fast as possible",
        termination_height=1.0,
        action_scale=0.4,  # ctrlrange is [-0.4, 0.4]
        frame_skip=5,  # 0.003 s timestep -> 0.015 s control step
        nconmax=24,  # measured: at most 9 contacts per world in random rollouts
        njmax=96,
    )
)
