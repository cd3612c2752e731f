"""The shipped tasks: observation shapes, the reward-state document, task metrics, and the registry."""

from __future__ import annotations

import dataclasses
import re

import mujoco
import numpy as np
import pytest
import torch
from conftest import zeros_action

from orso_warp.candidates import load_candidate_file
from orso_warp.task import Task, get_task, register_task, shipped_path, shipped_task_names

SHIPPED = ["cartpole", "ant", "humanoid", "ballbalance", "allegro_hand", "shadow_hand", "franka_cabinet"]


def _doc_shape(doc: str, n: int) -> tuple[int, ...]:
    """The shape a reward-state doc line declares, e.g. "(N, 3) ..." -> (n, 3), "() ..." -> ()."""
    m = re.match(r"\(([^)]*)\)", doc)
    assert m, f"doc line does not start with a shape: {doc!r}"
    dims = [d.strip() for d in m.group(1).split(",") if d.strip()]
    return tuple(n if d == "N" else int(d) for d in dims)


def test_shipped_task_names():
    assert shipped_task_names() == sorted(SHIPPED)
    for name in SHIPPED:
        task = get_task(name)
        assert task.name == name and task.mjcf.is_file() and task.human_reward.is_file()
        assert task.candidates_dir == shipped_path("rewards", name)
        assert get_task(name) is task  # loaded once, then served from the registry


@pytest.mark.parametrize("task_name", SHIPPED)
def test_observations_and_reward_state_match_their_documents(env_factory, task_name):
    n = 6
    env = env_factory(task_name, num_envs=n, reward="human")
    task = env.task
    obs = env.get_observations()["policy"]
    assert obs.shape == (n, task.num_obs) and obs.dtype == torch.float32
    assert torch.isfinite(obs).all()
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        obs, rew, dones, extras = env.step(torch.rand(n, env.num_actions, generator=gen) * 2 - 1)
        assert obs["policy"].shape == (n, task.num_obs) and torch.isfinite(obs["policy"]).all()
        assert rew.shape == (n,) and torch.isfinite(rew).all()
        assert dones.shape == (n,) and dones.dtype == torch.bool
    state = env.reward_state
    assert set(state) == set(task.reward_state_doc)
    for key, doc in task.reward_state_doc.items():
        assert tuple(state[key].shape) == _doc_shape(doc, n), (key, doc)
        if state[key].dtype.is_floating_point:
            assert torch.isfinite(state[key]).all(), key
    # Documented per-world tensors are exactly those with leading dim N.
    per_world = {k for k, d in task.reward_state_doc.items() if d.startswith("(N")}
    assert per_world == {k for k, v in state.items() if v.dim() > 0 and v.shape[0] == n}
    assert "task_metric" in per_world
    table = task.reward_state_markdown()
    assert table.count("\n") == len(task.reward_state_doc) + 1 and "`task_metric`" in table
    # The human reward reads only documented names and gives one finite value per world.
    reward, comps = load_candidate_file(task.human_reward).fn(state)
    assert reward.shape == (n,) and torch.isfinite(reward).all() and comps


def _pushed_metric(env_factory, variant, task_name: str, speed: float) -> float:
    """Episode metric of a 5-step episode in which the root is driven along x at ``speed`` m/s."""
    env = env_factory(variant(task_name, episode_length=5), num_envs=4)
    for step in range(5):
        env.sim.qvel[:, 0] = speed  # a constant push of the root's world-frame x velocity
        _, _, dones, extras = env.step(zeros_action(env))
        assert dones.all() == (step == 4) and not extras["terminated"].any()
    assert extras["time_outs"].all()
    metric = extras["episode_metric"]
    assert torch.isfinite(metric).all()
    return metric


@pytest.mark.parametrize("task_name", ["ant", "humanoid"])
def test_locomotion_metric_follows_forward_speed(env_factory, variant, task_name):
    fwd = _pushed_metric(env_factory, variant, task_name, 2.0)
    back = _pushed_metric(env_factory, variant, task_name, -2.0)
    # The metric is the mean speed toward +x in m/s: about the push, minus what one step of dynamics loses.
    assert ((fwd > 1.0) & (fwd < 2.5)).all(), fwd
    assert ((back < -1.0) & (back > -2.5)).all(), back
    still = _pushed_metric(env_factory, variant, task_name, 0.0)
    assert (still.abs() < 0.5).all(), still


def test_locomotion_progress_is_speed_toward_target(env_factory):
    env = env_factory("humanoid", num_envs=2)
    env.sim.qvel[:, 0] = torch.tensor([1.0, -1.0])
    env.step(zeros_action(env))
    state = env.reward_state
    dx = state["torso_position"][:, 0] - torch.zeros(2)  # the root starts at x = 0
    assert torch.allclose(state["progress"], dx / env.dt, atol=1e-2)
    assert torch.allclose(state["progress"], state["task_metric"])
    assert state["progress"][0] > 0.5 and state["progress"][1] < -0.5
    assert torch.allclose(state["up_proj"], state["up_vector"][:, 2])


def test_locomotion_termination_height(env_factory):
    env = env_factory("humanoid", num_envs=3)
    env.sim.qpos[1, 2] = 0.5  # torso below 1.0 m
    _, _, dones, extras = env.step(zeros_action(env))
    assert extras["terminated"].tolist() == [False, True, False] and dones[1]
    assert env.reward_state["terminated"].tolist() == [False, True, False]


@pytest.mark.parametrize("task_name", ["ant", "humanoid"])
def test_locomotion_torso_frame_matches_mujoco(env_factory, task_name):
    """The torso-frame kernels against MuJoCo C's quaternion rotation, for random poses and velocities."""
    n = 5
    env = env_factory(task_name, num_envs=n)
    gen = torch.Generator().manual_seed(1)
    quat = torch.randn(n, 4, generator=gen)
    env.sim.qpos[:, 0:3] = torch.randn(n, 3, generator=gen) * 3
    env.sim.qpos[:, 3:7] = quat / quat.norm(dim=1, keepdim=True)
    env.sim.qvel[:] = torch.randn(env.sim.qvel.shape, generator=gen)
    env.actions[:] = torch.rand(env.actions.shape, generator=gen) * 2 - 1
    state, obs = env.task.reward_state(env), env.task.observations(env)

    def rotate(q, v, inverse=False):
        q = q.copy()
        if inverse:
            mujoco.mju_negQuat(q, q.copy())
        out = np.zeros(3)
        mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=np.float64), q)
        return out

    qpos, qvel, target = (t.double().numpy() for t in (env.sim.qpos, env.sim.qvel, env.buffers["target"]))
    j = env.num_actions
    for i in range(n):
        q = qpos[i, 3:7]
        up, heading = rotate(q, [0, 0, 1]), rotate(q, [1, 0, 0])
        to_target = np.array([*(target[i, :2] - qpos[i, :2]), 0.0])
        to_target /= np.linalg.norm(to_target)
        heading_flat = np.array([heading[0], heading[1], 0.0]) / np.linalg.norm(heading[:2])
        target_local = rotate(q, to_target, inverse=True)
        angle = np.arctan2(target_local[1], target_local[0])
        joints = env.mjm.actuator_trnid[:, 0]  # actuator order
        jpos, jvel = qpos[i, env.mjm.jnt_qposadr[joints]], qvel[i, env.mjm.jnt_dofadr[joints]]
        lo, hi = env.mjm.jnt_range[joints, 0], env.mjm.jnt_range[joints, 1]
        scaled = 2 * (jpos - lo) / (hi - lo) - 1
        gravity = rotate(q, [0, 0, -1], inverse=True)
        expected_state = {
            "up_vector": up, "heading_vector": heading, "up_proj": up[2],
            "heading_proj": heading_flat @ to_target, "torso_ang_velocity": rotate(q, qvel[i, 3:6]),
            "dof_pos_scaled": scaled, "dof_pos": jpos, "dof_vel": jvel, "projected_gravity": gravity,
        }  # fmt: skip
        for key, want in expected_state.items():
            np.testing.assert_allclose(state[key][i].numpy(), want, atol=1e-5, err_msg=key)
        expected_obs = np.concatenate([
            [qpos[i, 2]], rotate(q, qvel[i, 0:3], inverse=True), qvel[i, 3:6] * 0.25, [up[2]],
            [heading_flat @ to_target, np.sin(angle), np.cos(angle)], gravity, scaled, jvel * 0.1,
            env.actions[i].double().numpy(),
        ])  # fmt: skip
        assert obs.shape == (n, 14 + 3 * j)
        np.testing.assert_allclose(obs[i].numpy(), expected_obs, atol=1e-5)


@pytest.mark.parametrize("task_name", ["ant", "humanoid"])
def test_reward_state_joints_are_in_actuator_order(env_factory, task_name):
    """Column k of every per-joint reward-state entry is the joint actions[:, k] drives (MuJoCo's own
    actuator_trnid), so an energy term actions * dof_vel multiplies each motor by its own joint's speed."""
    env = env_factory(task_name, num_envs=2)
    mjm = env.mjm
    joints = mjm.actuator_trnid[:, 0]
    env.sim.qpos[:, 7:] = torch.linspace(-0.3, 0.3, mjm.nq - 7)  # a distinct value per joint
    env.sim.qvel[:, 6:] = torch.linspace(-2.0, 2.0, mjm.nv - 6)
    state = env.task.reward_state(env)
    qpos, qvel = env.sim.qpos[0].double().numpy(), env.sim.qvel[0].double().numpy()
    np.testing.assert_allclose(state["dof_pos"][0].numpy(), qpos[mjm.jnt_qposadr[joints]], atol=1e-6)
    np.testing.assert_allclose(state["dof_vel"][0].numpy(), qvel[mjm.jnt_dofadr[joints]], atol=1e-6)
    np.testing.assert_allclose(state["dof_limit_lower"].numpy(), mjm.jnt_range[joints, 0], atol=1e-6)
    np.testing.assert_allclose(state["dof_limit_upper"].numpy(), mjm.jnt_range[joints, 1], atol=1e-6)
    assert state["actions"].shape[1] == state["dof_vel"].shape[1] == mjm.nu
    assert "actuator order" in env.task.reward_state_doc["dof_vel"]


def test_cartpole_reward_state_follows_its_actuator(env_factory):
    env = env_factory("cartpole", num_envs=2)
    (joint,) = env.mjm.actuator_trnid[:, 0]  # the one motor pushes the cart
    env.sim.qpos[:] = torch.tensor([0.25, -0.1])
    assert env.task.reward_state(env)["cart_pos"][0] == pytest.approx(0.25)
    assert env.mjm.jnt_qposadr[joint] == 0


def test_cartpole_metric_is_the_episode_length(env_factory, variant):
    """Summed per-step metric = control steps upright, whether the episode times out or fails."""
    env = env_factory(variant("cartpole", episode_length=6), num_envs=3)
    for _ in range(3):
        _, _, dones, _ = env.step(zeros_action(env))
        assert not dones.any()
    env.sim.qpos[0, 1] = 0.5  # world 0 fails on its 4th step
    lengths, metrics = torch.zeros(3), torch.zeros(3)
    for _ in range(3):
        _, _, dones, extras = env.step(zeros_action(env))
        lengths += extras["episode_length"]
        metrics += torch.nan_to_num(extras["episode_metric"], nan=0.0)
    assert lengths.tolist() == [4, 6, 6]
    assert torch.equal(metrics, lengths)  # the metric counts control steps (task.metric_doc)
    assert "steps" in get_task("cartpole").metric_doc


def test_unknown_task_lists_known_tasks():
    with pytest.raises(KeyError, match=r"unknown task 'cartpoel'; known tasks: .*ant.*cartpole.*humanoid"):
        get_task("cartpoel")
    with pytest.raises(FileNotFoundError, match="task file not found"):
        get_task("/nonexistent/task.py")


def test_register_task_refuses_duplicates_and_non_tasks():
    task = get_task("cartpole")
    assert register_task(task) is task  # the same task again: a no-op
    other = dataclasses.replace(task, description="another cartpole")
    with pytest.raises(ValueError, match=r"already registered \(from .*envs/cartpole/task.py\); .*test_tasks.py defines"):
        register_task(other)
    assert register_task(other, overwrite=True) is other and get_task("cartpole") is other
    assert register_task(task, overwrite=True) is task
    with pytest.raises(TypeError, match="expects a Task"):
        register_task("cartpole")  # type: ignore[arg-type]


def test_task_checks_metric_reduction_and_documents_task_metric():
    base = get_task("cartpole")
    kwargs = {f: getattr(base, f) for f in Task.__dataclass_fields__}
    kwargs["reward_state_doc"] = {"x": "(N,) something"}
    task = Task(**{**kwargs, "name": "doc_check"})
    assert task.reward_state_doc["task_metric"].startswith("(N,) per-step task metric (summed")
    with pytest.raises(ValueError, match="metric_reduction must be 'mean' or 'sum'"):
        Task(**{**kwargs, "name": "bad", "metric_reduction": "max"})
