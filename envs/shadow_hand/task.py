"""ShadowHand: spin the cube in the 24-DoF Shadow hand to a random target orientation (Isaac Gym's ShadowHand).

Task metric: goal orientations reached per episode (Isaac Gym's consecutive successes; see
``orso_warp/manipulation.py`` for the exact definition). One control step = 0.04 s; the episode fails
when the cube drops (its centre 0.24 m from the in-hand position) and times out after 250 steps = 10 s.
Actions: 20, one joint position target per actuator, [-1, 1] -> the joint's range; each finger's distal
joint J0 follows its middle joint J1 (a joint equality), as the tendon-coupled real hand does.
"""

from pathlib import Path

from orso_warp.manipulation import ReorientationSpec, make_reorientation_task

TASK = make_reorientation_task(
    ReorientationSpec(
        name="shadow_hand",
        mjcf=Path(__file__).parent / "shadow_hand.xml",
        object_joint="object",
        fingertips=["fftip", "mftip", "rftip", "lftip", "thtip"],
        default_pose={},  # all joints at 0 (clipped into range): a flat hand, as Isaac Gym's default
        frame_skip=8,  # 5 ms timestep -> 0.04 s control step
        episode_length=250,
        nconmax=40,
        njmax=180,
    ),
    joints_doc="wrist WRJ1 WRJ0, first FFJ3-1, middle MFJ3-1, ring RFJ3-1, little LFJ4-1, thumb THJ4-0; "
    "first, middle, ring, little, thumb",
)
