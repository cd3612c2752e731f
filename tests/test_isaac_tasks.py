"""The four tasks after Isaac Gym's (BallBalance, AllegroHand, ShadowHand, FrankaCabinet): their physics,
contact and constraint sizes, per-joint order, task metrics, candidates and gymnasium ids, on the CPU.

The shapes of the observations and of the reward state against its document are checked for every
shipped task in tests/test_tasks.py.
"""

from __future__ import annotations

import ast

import gymnasium as gym
import mujoco
import mujoco_warp as mjw
import numpy as np
import pytest
import torch
from conftest import zeros_action

from orso_warp.candidates import candidate_files, validate_candidates
from orso_warp.gym_env import GYM_IDS
from orso_warp.task import get_task

NEW = ["ballbalance", "allegro_hand", "shadow_hand", "franka_cabinet"]
HANDS = ["allegro_hand", "shadow_hand"]
FINGERTIPS = {"allegro_hand": ["ff_tip", "mf_tip", "rf_tip", "th_tip"], "shadow_hand": ["fftip", "mftip", "rftip", "lftip", "thtip"]}
PER_JOINT = {  # reward-state entries per actuator: (positions, velocities, lower limits, upper limits)
    "ballbalance": ("leg_pos", "leg_vel", None, None),
    "allegro_hand": ("dof_pos", "dof_vel", "dof_limit_lower", "dof_limit_upper"),
    "shadow_hand": ("dof_pos", "dof_vel", "dof_limit_lower", "dof_limit_upper"),
    "franka_cabinet": ("dof_pos", "dof_vel", "dof_limit_lower", "dof_limit_upper"),
}
CAPACITY_BITS = int(mjw.OverflowType.ALL & ~(mjw.OverflowType.ITERATIONS | mjw.OverflowType.LS_ITERATIONS))


def _random_walk(env, steps: int, seed: int = 0):
    """Yield after each env step of a random walk of the actions (more sustained pushes than uniform noise)."""
    gen = torch.Generator().manual_seed(seed)
    a = torch.zeros(env.num_envs, env.num_actions)
    for _ in range(steps):
        a = (a + 0.5 * (torch.rand(a.shape, generator=gen) * 2 - 1)).clamp(-1, 1)
        yield env.step(a)


@pytest.mark.parametrize("name", NEW)
def test_random_rollouts_stay_within_the_contact_and_constraint_sizes(env_factory, name):
    """No world needs more contacts than nconmax or constraint rows than njmax, and none diverges."""
    env = env_factory(name, num_envs=8, reward="human")
    task, d = env.task, env.sim.d
    most_contacts = most_rows = 0
    for _ in _random_walk(env, 30):
        nacon = int(d.nacon.numpy()[0])
        if nacon:
            most_contacts = max(most_contacts, int(np.bincount(d.contact.worldid.numpy()[:nacon]).max()))
        most_rows = max(most_rows, int(d.nefc.numpy().max()))
        assert not (env.sim.overflow & CAPACITY_BITS).any()
    assert most_contacts <= task.nconmax and most_rows <= task.njmax, (most_contacts, most_rows)
    assert int(env.unstable_count) == 0
    assert torch.isfinite(env.sim.qpos).all()


@pytest.mark.parametrize("name", NEW)
def test_per_joint_entries_are_in_mujocos_actuator_order(env_factory, name):
    """Per-joint reward-state entries against MuJoCo C's own transmission: actuator_length/velocity."""
    n = 3
    env = env_factory(name, num_envs=n)
    mjm = env.mjm
    joints = mjm.actuator_trnid[:, 0]
    assert (mjm.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT).all() and np.allclose(mjm.actuator_gear[:, 0], 1)
    gen = torch.Generator().manual_seed(3)
    lo, hi = (torch.tensor(mjm.jnt_range[joints, k], dtype=torch.float32) for k in (0, 1))
    env.sim.qpos[:, mjm.jnt_qposadr[joints]] = lo + (hi - lo) * torch.rand(n, len(joints), generator=gen)
    env.sim.qvel[:] = torch.randn(env.sim.qvel.shape, generator=gen)
    env.sim.forward_kinematics()
    state = env.task.reward_state(env)
    pos, vel, lower, upper = PER_JOINT[name]
    data = mujoco.MjData(mjm)
    for i in range(n):
        data.qpos[:], data.qvel[:] = env.sim.qpos[i].double().numpy(), env.sim.qvel[i].double().numpy()
        data.act[:] = env.sim.act[i].double().numpy()
        mujoco.mj_forward(mjm, data)
        np.testing.assert_allclose(state[pos][i].numpy(), data.actuator_length, atol=1e-6, err_msg=pos)
        np.testing.assert_allclose(state[vel][i].numpy(), data.actuator_velocity, atol=1e-5, err_msg=vel)
        if name == "franka_cabinet":  # the servo targets: each actuator's activation
            np.testing.assert_allclose(state["dof_targets"][i].numpy(), data.act[mjm.actuator_actadr], atol=1e-6)
    if lower:
        np.testing.assert_allclose(state[lower].numpy(), mjm.jnt_range[joints, 0], atol=1e-6)
        np.testing.assert_allclose(state[upper].numpy(), mjm.jnt_range[joints, 1], atol=1e-6)
    # Actions drive the actuators in the same order: ctrl[k] = action[k] x scale[k].
    assert "actuator order" in env.task.reward_state_doc["actions"]


@pytest.mark.parametrize("name", NEW)
def test_shipped_candidates_pass_validation(name, tmp_path):
    """At least 6 candidates (the human one, variants, weak and adversarial ones, each saying which), all valid."""
    task = get_task(name)
    files = candidate_files(task.candidates_dir)
    assert len(files) >= 6 and task.human_reward in files
    kinds = {f.stem: ast.get_docstring(ast.parse(f.read_text())).split(":")[0].split()[0] for f in files}
    assert kinds["human"] == "Human-engineered"
    assert set(kinds.values()) == {"Human-engineered", "Variant", "Weak", "Adversarial"}, kinds
    report = validate_candidates({f.stem: f.read_text() for f in files}, task, tmp_path, num_envs=8, steps=20)
    assert report.rejected == {} and len(report.valid) == len(files)


@pytest.mark.parametrize("gym_id", [i for i, t in GYM_IDS.items() if t in NEW])
def test_gymnasium_ids(gym_id):
    env = gym.make(gym_id, num_envs=2, device="cpu")
    obs, _ = env.reset(seed=1)
    n_act = env.unwrapped.single_action_space.shape[0]
    obs2, rew, terminated, truncated, info = env.step(np.zeros((2, n_act), dtype=np.float32))
    assert obs.shape == obs2.shape == (2, env.unwrapped.env.num_obs) and rew.shape == (2,)
    assert torch.isfinite(rew).all() and not terminated.any()
    env.close()


# -- BallBalance --------------------------------------------------------------------------------------------
def test_ballbalance_tray_holds_a_resting_ball(env_factory):
    """The three closed leg loops hold the tray level at its height; a ball at rest on its centre stays."""
    from envs.ballbalance import task as bb

    env = env_factory("ballbalance", num_envs=2)
    env.sim.qpos[:, bb.BALL_QADR : bb.BALL_QADR + 3] = torch.tensor([0.0, 0.0, 0.5 + 0.01 + bb.BALL_RADIUS])
    env.sim.qvel[:] = 0.0
    for _ in range(50):
        _, _, dones, _ = env.step(zeros_action(env))
        assert not dones.any()
    state = env.reward_state
    assert (state["tray_normal"][:, 2] > 0.999).all() and ((state["tray_pos"][:, 2] - 0.5).abs() < 0.01).all()
    assert (state["ball_dist"] < 0.01).all()
    assert torch.allclose(state["ball_pos_tray"][:, 2], torch.tensor(bb.BALL_RADIUS), atol=2e-3)


def test_ballbalance_metric_is_the_episode_length(env_factory, variant):
    from envs.ballbalance import task as bb

    env = env_factory(variant("ballbalance", episode_length=6), num_envs=3)
    env.sim.qvel[:, bb.BALL_VADR : bb.BALL_VADR + 3] = 0.0
    env.sim.qpos[:, bb.BALL_QADR : bb.BALL_QADR + 2] = 0.0  # centred: no world falls by itself
    for _ in range(3):
        _, _, dones, _ = env.step(zeros_action(env))
        assert not dones.any()
    env.sim.qpos[0, bb.BALL_QADR : bb.BALL_QADR + 3] = torch.tensor([0.4, 0.0, 0.3])  # world 0: off the tray
    lengths, metrics = torch.zeros(3), torch.zeros(3)
    for step in range(3):
        _, _, dones, extras = env.step(zeros_action(env))
        if step == 0:
            assert extras["terminated"].tolist() == [True, False, False]
        lengths += extras["episode_length"]
        metrics += torch.nan_to_num(extras["episode_metric"], nan=0.0)
    assert lengths.tolist() == [4, 6, 6] and torch.equal(metrics, lengths)


# -- the hands ----------------------------------------------------------------------------------------------
def _quat_angle(q: np.ndarray, goal: np.ndarray) -> float:
    """MuJoCo C's quaternion algebra: the angle of q * conj(goal)."""
    inv, diff = np.zeros(4), np.zeros(4)
    mujoco.mju_negQuat(inv, goal)
    mujoco.mju_mulQuat(diff, q / np.linalg.norm(q), inv)
    return 2 * np.arcsin(min(np.linalg.norm(diff[1:]), 1.0))


@pytest.mark.parametrize("name", HANDS)
def test_hand_reset_draws_goals_and_a_cube_in_the_hand(env_factory, name):
    env = env_factory(name, num_envs=4)
    goal = env.buffers["goal_rot"]
    assert torch.allclose(goal.norm(dim=1), torch.ones(4)) and not torch.equal(goal[0], goal[1])
    adr = env.mjm.joint("object").qposadr[0]
    start = torch.tensor(env.mjm.qpos0[adr : adr + 3], dtype=torch.float32)
    assert ((env.sim.qpos[:, adr : adr + 3] - start).abs() <= 0.01 + 1e-6).all()
    assert (env.buffers["successes"] == 0).all()


@pytest.mark.parametrize("name", HANDS)
def test_hand_success_counts_and_draws_a_new_goal(env_factory, variant, name):
    """A cube turned to its goal counts one success (the metric), the next goal is new; a dropped cube ends
    the episode; rot_dist is MuJoCo C's rotation angle to the goal the step was scored against."""
    settle, length = 16, 20
    env = env_factory(variant(name, episode_length=length), num_envs=3)
    adr = env.mjm.joint("object").qposadr[0]
    for _ in range(settle):  # the fingers move to their zero-action targets; the cube comes to rest
        env.step(zeros_action(env))
    env.buffers["goal_rot"][0] = env.sim.qpos[0, adr + 3 : adr + 7]  # world 0: its goal is where it is
    env.sim.qpos[2, adr + 2] -= 0.3  # world 2: the cube dropped
    old_goal = env.buffers["goal_rot"].clone()
    _, _, dones, extras = env.step(zeros_action(env))
    state = env.reward_state
    assert state["goal_reached"].tolist() == [True, False, False] and state["successes"].tolist() == [1, 0, 0]
    assert extras["terminated"].tolist() == [False, False, True] and state["terminated"][2]
    assert torch.equal(state["goal_rot"][:2], old_goal[:2])  # scored against the old goal ...
    assert not torch.allclose(env.buffers["goal_rot"][0], old_goal[0])  # ... and a new one follows
    assert torch.equal(env.buffers["goal_rot"][1], old_goal[1])
    for i in range(2):
        want = _quat_angle(state["object_rot"][i].double().numpy(), state["goal_rot"][i].double().numpy())
        assert abs(float(state["rot_dist"][i]) - want) < 1e-4
    assert float(state["rot_dist"][0]) <= 0.1 < float(state["rot_dist"][1])
    assert extras["episode_metric"][2] == 0  # the dropped cube's episode: no success
    for _ in range(length - settle - 1):
        _, _, dones, extras = env.step(zeros_action(env))
    assert dones[:2].all() and extras["time_outs"][:2].all()
    assert extras["episode_metric"][0] == 1 and extras["episode_metric"][1] == 0  # goals reached per episode


@pytest.mark.parametrize("name", HANDS)
def test_hand_observation_layout(env_factory, name):
    """The observation's blocks, as documented in make_reorientation_task, against the reward state and
    MuJoCo C's quaternion product."""
    env = env_factory(name, num_envs=2)
    gen = torch.Generator().manual_seed(4)
    env.step(torch.rand(2, env.num_actions, generator=gen) * 2 - 1)
    obs, state = env.task.observations(env), env.task.reward_state(env)
    j, f = env.num_actions, state["fingertip_pos"].shape[1]
    assert obs.shape == (2, 3 * j + 21 + 3 * f)
    goal = env.buffers["goal_rot"]  # the goal the policy sees: the current one
    c = 2 * j
    blocks = {
        "dof_pos_scaled": (obs[:, :j], state["dof_pos_scaled"]),
        "dof_vel": (obs[:, j:c], 0.2 * state["dof_vel"]),
        "object_pos": (obs[:, c : c + 3], state["object_pos"] - state["goal_pos"]),
        "object_rot": (obs[:, c + 3 : c + 7], state["object_rot"]),
        "object_linvel": (obs[:, c + 7 : c + 10], state["object_linvel"]),
        "object_angvel": (obs[:, c + 10 : c + 13], 0.2 * state["object_angvel"]),
        "goal_rot": (obs[:, c + 13 : c + 17], goal),
        "fingertips": (obs[:, c + 21 : c + 21 + 3 * f], (state["fingertip_pos"] - state["object_pos"][:, None]).flatten(1)),
        "actions": (obs[:, c + 21 + 3 * f :], env.actions),
    }  # fmt: skip
    for key, (got, want) in blocks.items():
        torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5, msg=key)
    for i in range(2):
        diff, inv = np.zeros(4), np.zeros(4)
        mujoco.mju_negQuat(inv, goal[i].double().numpy())
        mujoco.mju_mulQuat(diff, state["object_rot"][i].double().numpy(), inv)
        np.testing.assert_allclose(obs[i, c + 17 : c + 21].numpy(), diff, atol=1e-5)
    # The fingertip bodies are where the fingertips are: MuJoCo C's kinematics agree.
    data = mujoco.MjData(env.mjm)
    data.qpos[:] = env.sim.qpos[0].double().numpy()
    mujoco.mj_kinematics(env.mjm, data)
    tips = [env.mjm.body(b).id for b in FINGERTIPS[name]]
    np.testing.assert_allclose(state["fingertip_pos"][0].numpy(), data.xpos[tips], atol=1e-5)


# -- FrankaCabinet ------------------------------------------------------------------------------------------
def _franka_ik(mjm: mujoco.MjModel, x: float, z: float, q: np.ndarray) -> np.ndarray:
    """Joint positions putting the grasp point at (x, 0, z), approach +x, fingers opening along z (C MuJoCo)."""
    d = mujoco.MjData(mjm)
    grasp, hand = mjm.body("grasp").id, mjm.body("hand").id
    q = q.copy()
    for _ in range(200):
        d.qpos[:9] = q
        mujoco.mj_kinematics(mjm, d)
        mujoco.mj_comPos(mjm, d)
        r = d.xmat[hand].reshape(3, 3)
        err = np.concatenate([[x, 0, z] - d.xpos[grasp], np.cross(r[:, 2], [1, 0, 0]) + np.cross(r[:, 1], [0, 0, 1])])
        jp, jr = np.zeros((3, mjm.nv)), np.zeros((3, mjm.nv))
        mujoco.mj_jacBody(mjm, d, jp, jr, grasp)
        jac = np.vstack([jp, jr])[:, :7]
        jac[:, [0, 2, 4]] = 0  # a planar arm: joints 1, 3, 5 stay at 0
        q[:7] += 0.5 * jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err)
    return q


def test_franka_scripted_pull_opens_the_drawer(env_factory, variant):
    """Grasp the handle and pull along a straight line (servo targets written directly): the drawer
    opens past 0.39 m and the episode's metric is 1, counted once."""
    from envs.franka_cabinet import task as fc

    length = 250
    env = env_factory(variant("franka_cabinet", episode_length=length), num_envs=2)
    start = torch.tensor(fc.DEFAULT_POSE)
    env.sim.qpos[:, :9], env.sim.act[:] = start, start
    at_handle = torch.tensor(_franka_ik(env.mjm, 0.7, 0.7, np.array(fc.DEFAULT_POSE)), dtype=torch.float32)
    path = [at_handle.numpy()]
    for x in np.linspace(0.7, 0.28, 100):
        path.append(_franka_ik(env.mjm, x, 0.7, path[-1]))
    targets = [start + (at_handle - start) * min(1.0, (k + 1) / 80) for k in range(100)]  # reach
    closed = at_handle.clone()
    closed[7:] = 0.0
    targets += [closed] * 30  # close the fingers on the handle
    targets += [torch.tensor(np.r_[q[:7], 0.0, 0.0], dtype=torch.float32) for q in path[1:]]  # pull
    targets += [targets[-1]] * (length - len(targets))
    total = torch.zeros(2)
    for k, t in enumerate(targets):
        env.sim.act[:] = t
        _, _, dones, extras = env.step(zeros_action(env))
        assert not extras["terminated"].any()
        total += torch.nan_to_num(extras["episode_metric"], nan=0.0)
        if k == len(targets) - 2:
            assert (env.reward_state["drawer_pos"] > 0.39).all() and env.reward_state["opened"].all()
    assert dones.all() and extras["time_outs"].all()
    assert total.tolist() == [1.0, 1.0]


def test_franka_fingers_past_the_handle_end_the_episode(env_factory):
    env = env_factory("franka_cabinet", num_envs=2)
    beside = torch.tensor([0.5, 1.1, 0.0, -0.7, 0.0, 3.0, -0.7854, 0.04, 0.04])  # fingers at x 0.8, beside the cabinet
    env.sim.qpos[1, :9], env.sim.act[1] = beside, beside
    _, _, dones, extras = env.step(zeros_action(env))
    assert extras["terminated"].tolist() == [False, True]
    assert env.reward_state["lfinger_pos"][1, 0] > env.reward_state["handle_pos"][1, 0] + 0.04


# -- training signal (issue 15) -------------------------------------------------------------------------------
ISAAC_PPO = {  # Isaac Gym's cfg/train/<Task>PPO.yaml, in rsl-rl's terms (minibatches: its batch / minibatch_size)
    "allegro_hand": {"hidden_dims": (512, 256, 128), "num_steps_per_env": 8, "num_mini_batches": 4,
                     "num_learning_epochs": 5, "learning_rate": 5e-3, "desired_kl": 0.02, "reward_scale": 0.01},
    "shadow_hand": {"hidden_dims": (512, 512, 256, 128), "num_steps_per_env": 8, "num_mini_batches": 4,
                    "num_learning_epochs": 5, "learning_rate": 5e-4, "desired_kl": 0.016, "reward_scale": 0.01},
    "franka_cabinet": {"hidden_dims": (256, 128, 64), "num_steps_per_env": 16, "num_mini_batches": 8,
                       "num_learning_epochs": 8, "learning_rate": 5e-4, "desired_kl": 0.008, "reward_scale": 0.01},
}  # fmt: skip


@pytest.mark.parametrize("name", list(ISAAC_PPO))
def test_isaac_tasks_train_with_isaac_gyms_ppo_settings(name):
    """The task's PPO settings reach the run's PPOConfig (they were PPOConfig's defaults before), Isaac Gym's
    x 0.01 reward scale among them: rsl-rl's value clipping (0.2 per update) cannot follow the human reward's
    returns in the hundreds (a goal reached gives 250)."""
    from orso_warp.config import OrsoConfig

    task = get_task(name)
    ppo = OrsoConfig(task=name).for_task(task).ppo
    for key, want in ISAAC_PPO[name].items():
        assert getattr(ppo, key) == want, key
