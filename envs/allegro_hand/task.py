"""AllegroHand: spin the cube in the 16-DoF Allegro hand to a random target orientation (Isaac Gym's AllegroHand).

Task metric: goal orientations reached per episode (Isaac Gym's consecutive successes; see
``orso_warp/manipulation.py`` for the exact definition). One control step = 0.04 s; the episode fails
when the cube drops (its centre 0.24 m from the in-hand position) and times out after 250 steps = 10 s.
Actions: one joint position target per actuator, [-1, 1] -> the joint's range.
"""

from pathlib import Path

from orso_warp.manipulation import ReorientationSpec, make_reorientation_task

TASK = make_reorientation_task(
    ReorientationSpec(
        name="allegro_hand",
        mjcf=Path(__file__).parent / "allegro_hand.xml",
        object_joint="object",
        fingertips=["ff_tip", "mf_tip", "rf_tip", "th_tip"],
        default_pose={},  # all joints at 0 (the thumb's base at its lower limit, 0.263 rad)
        frame_skip=8,  # 5 ms timestep -> 0.04 s control step
        episode_length=250,
        nconmax=32,
        njmax=160,
    ),
    joints_doc="index ffj0-3, middle mfj0-3, ring rfj0-3, thumb thj0-3; index, middle, ring, thumb",
)
