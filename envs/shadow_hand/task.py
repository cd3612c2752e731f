"""ShadowHand: spin the cube in the 24-DoF Shadow hand to a random target orientation (Isaac Gym's ShadowHand).

Task metric: goal orientations reached per episode (Isaac Gym's consecutive successes; see
``orso_warp/manipulation.py`` for the exact definition). One control step = 0.04 s; the episode fails
when the cube drops (its centre 0.24 m from the in-hand position) and times out after 250 steps = 10 s.
Actions: 20, one joint position target per actuator, [-1, 1] -> the joint's range; each finger's distal
joint J0 follows its middle joint J1 (a joint equality), as the tendon-coupled real hand does.
The episode length is Isaac Gym's ShadowHand's in seconds (600 steps at 60 Hz = 10 s).

PPO settings: Isaac Gym's ShadowHandPPO.yaml (rl_games) where rsl-rl has the knob: MLP 512-512-256-128,
horizon 8, 5 epochs, 4 minibatches (its 16384 x 8 / 32768), learning rate 5e-4, adaptive with KL 0.016.
Its reward_shaper scale_value 0.01 as ``reward_scale`` (the learner sees every candidate's reward x 0.01;
rsl-rl has no value normalisation, and its value clipping cannot follow returns in the hundreds).
n_iters: Isaac's max_epochs 5000, at a quarter of its 16384 worlds (a guess).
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
        n_iters=5000,
        ppo={"num_steps_per_env": 8, "hidden_dims": (512, 512, 256, 128), "num_learning_epochs": 5,
             "num_mini_batches": 4, "learning_rate": 5e-4, "schedule": "adaptive", "desired_kl": 0.016, "reward_scale": 0.01},  # fmt: skip
    ),
    joints_doc="wrist WRJ1 WRJ0, first FFJ3-1, middle MFJ3-1, ring RFJ3-1, little LFJ4-1, thumb THJ4-0; "
    "first, middle, ring, little, thumb",
)
