"""OrsoEnv: masked and automatic resets, termination vs time-out, per-block rewards, instability handling,
state round trip and action checking."""

from __future__ import annotations

import pytest
import torch
import warp as wp
from conftest import HostRoundTrips, zeros_action

from orso_warp.env import RewardSlot

CARTPOLE_QPOS, CARTPOLE_QVEL = 0.1, 0.25  # cartpole's reset distribution: uniform +-0.1 rad/m, +-0.25 /s


def _snapshot(env) -> dict[str, torch.Tensor]:
    s = env.get_state()
    s["sim/time"] = env.sim.time.clone()
    return s


def _assert_rows_equal(a: dict, b: dict, rows: torch.Tensor, skip=()):
    for k in a:
        if k in skip:
            continue
        assert torch.equal(a[k][rows], b[k][rows]), k


# -- masked reset -------------------------------------------------------------------------------------
@pytest.mark.parametrize("task_name", ["cartpole", "ant"])
def test_reset_worlds_touches_only_masked_worlds(env_factory, task_name):
    env = env_factory(task_name, num_envs=6)
    gen = torch.Generator().manual_seed(1)
    for _ in range(4):
        env.step(torch.rand(6, env.num_actions, generator=gen) * 0.6 - 0.3)
    assert (env.episode_length_buf == 4).all()
    before = _snapshot(env)
    mask = torch.tensor([True, False, False, True, False, True])
    obs = env.reset_worlds(mask)["policy"]
    after = _snapshot(env)
    _assert_rows_equal(before, after, ~mask)
    assert env.episode_length_buf.tolist() == [0, 4, 4, 0, 4, 0]
    assert (env.metric_sum[mask] == 0).all() and (env.sim.time[mask] == 0).all()
    assert (env.actions[mask] == 0).all()
    # The reset worlds are at the task's initial-state distribution, freshly drawn per world.
    q, v = env.sim.qpos[mask], env.sim.qvel[mask]
    if task_name == "cartpole":
        assert (q.abs() <= CARTPOLE_QPOS).all() and (v.abs() <= CARTPOLE_QVEL).all()
    else:
        qpos0 = torch.tensor(env.mjm.qpos0, dtype=torch.float32)
        assert torch.equal(q[:, :7], qpos0[:7].expand(3, -1))  # root pose exactly qpos0
        assert ((q[:, 7:] - qpos0[7:]).abs() <= 0.1).all() and (v.abs() <= 0.1).all()
        assert env.buffers["potentials"][mask].allclose(-(1000.0 - q[:, 0]) / env.dt)
    assert not torch.equal(q[0], q[1]), "every reset world must get its own noise"
    # The returned observations describe the new state.
    assert torch.equal(obs, env.task.observations(env))


def test_auto_reset_in_step_touches_only_done_worlds(env_factory):
    """Two envs with the same seed; in one, world 1's pole is pushed past 0.4 rad: only world 1 differs."""
    ref, env = env_factory("cartpole", num_envs=5), env_factory("cartpole", num_envs=5)
    for _ in range(3):
        ref.step(zeros_action(ref))
        env.step(zeros_action(env))
    env.sim.qpos[1, 1] = 0.6
    a = torch.full((5, 1), 0.3)
    _, _, ref_dones, _ = ref.step(a)
    obs, _, dones, extras = env.step(a)
    assert not ref_dones.any()
    assert dones.tolist() == [False, True, False, False, False]
    keep = ~dones
    _assert_rows_equal(_snapshot(ref), _snapshot(env), keep)
    assert env.episode_length_buf.tolist() == [4, 0, 4, 4, 4]
    assert env.sim.time[1] == 0 and (env.sim.time[keep] > 0).all()
    assert env.sim.qpos[1].abs().max() <= CARTPOLE_QPOS and env.sim.qvel[1].abs().max() <= CARTPOLE_QVEL
    assert (env.actions[1] == 0).all() and (env.actions[keep] == 0.3).all()
    assert extras["episode_length"].tolist() == [0, 4, 0, 0, 0]
    # The returned observation of world 1 is the new episode's first one.
    assert torch.equal(obs["policy"][1], torch.cat([env.sim.qpos[1], env.sim.qvel[1]]))


def test_reset_refreshes_body_poses_for_kinematic_tasks(env_factory, variant):
    env = env_factory(variant("ant", needs_kinematics=True), num_envs=4)
    torso = env.sim.body_id("torso")
    for _ in range(3):
        env.step(torch.ones(4, env.num_actions))
    assert torch.allclose(env.sim.xpos[:, torso], env.sim.qpos[:, :3], atol=1e-5)  # kept fresh by step
    env.sim.qpos[2, 9] = float("nan")  # world 2 diverges and is auto-reset inside the next step
    env.step(torch.ones(4, env.num_actions))
    env.reset_worlds(torch.tensor([True, False, False, False]))
    assert torch.allclose(env.sim.xpos[:, torso], env.sim.qpos[:, :3], atol=1e-5)


# -- termination, time-out, dones, episode metric ---------------------------------------------------
def test_pole_past_limit_terminates_and_is_not_a_time_out(env_factory):
    env = env_factory("cartpole", num_envs=4)
    env.sim.qpos[2, 1] = 0.45
    env.sim.qpos[3, 0] = 1.9  # cart off the rail (|x| > 1.8)
    _, _, dones, extras = env.step(zeros_action(env))
    assert extras["terminated"].tolist() == [False, False, True, True]
    assert not extras["time_outs"].any()
    assert torch.equal(dones, extras["terminated"] | extras["time_outs"])
    metric = extras["episode_metric"]
    assert torch.isfinite(metric).tolist() == dones.tolist()
    assert metric[2:].tolist() == [1.0, 1.0]  # one control step upright


def test_time_out_at_exactly_episode_length(env_factory, variant):
    env = env_factory(variant("cartpole", episode_length=5), num_envs=4)
    for step in range(1, 11):
        _, _, dones, extras = env.step(zeros_action(env))
        at_limit = step % 5 == 0
        assert extras["time_outs"].all() == at_limit and extras["time_outs"].any() == at_limit, step
        assert not extras["terminated"].any()
        assert torch.equal(dones, extras["terminated"] | extras["time_outs"] | extras["unstable"])
        assert torch.isfinite(extras["episode_metric"]).tolist() == dones.tolist()
        if at_limit:
            assert extras["episode_length"].tolist() == [5] * 4
            assert extras["episode_metric"].tolist() == [5.0] * 4  # control steps upright
            assert (env.episode_length_buf == 0).all()


def test_termination_on_the_last_step_is_not_a_time_out(env_factory, variant):
    env = env_factory(variant("cartpole", episode_length=3), num_envs=2)
    env.step(zeros_action(env))
    env.step(zeros_action(env))
    env.sim.qpos[0, 1] = -0.5
    _, _, dones, extras = env.step(zeros_action(env))
    assert extras["terminated"].tolist() == [True, False]
    assert extras["time_outs"].tolist() == [False, True]
    assert dones.all()


# -- rewards per block ------------------------------------------------------------------------------
def test_each_reward_block_gets_its_own_function(env_factory):
    env = env_factory("cartpole", num_envs=8)
    seen = {}

    def cart(state):
        seen["a"] = {k: tuple(v.shape) for k, v in state.items()}
        return state["cart_pos"] * 1.0, {}

    def pole(state):
        seen["b"] = {k: tuple(v.shape) for k, v in state.items()}
        return state["pole_angle"] * 10.0 + 1.0, {}

    env.set_reward_slots([RewardSlot(slice(0, 3), cart, "cart"), RewardSlot(slice(3, 6), pole, "pole")])
    _, rew, dones, _ = env.step(torch.full((8, 1), 0.1))
    assert not dones.any()
    assert torch.equal(rew[0:3], env.sim.qpos[0:3, 0])
    assert torch.allclose(rew[3:6], env.sim.qpos[3:6, 1] * 10.0 + 1.0)
    assert (rew[6:] == 0).all()  # uncovered slots
    for s in seen.values():
        assert s["cart_pos"] == (3,) and s["actions"] == (3, 1) and s["task_metric"] == (3,)
        assert s["dt"] == ()  # constants are passed whole


def test_bad_reward_blocks_are_refused(env_factory):
    env = env_factory("cartpole", num_envs=8)

    def f(state):
        return state["cart_pos"], {}

    with pytest.raises(ValueError, match="overlaps"):
        env.set_reward_slots([RewardSlot(slice(0, 4), f), RewardSlot(slice(3, 8), f)])
    with pytest.raises(ValueError, match="outside 0..8"):
        env.set_reward_slots([RewardSlot(slice(4, 9), f)])
    with pytest.raises(ValueError, match="outside"):
        env.set_reward_slots([RewardSlot(slice(5, 5), f)])
    with pytest.raises(ValueError, match="outside"):
        env.set_reward_slots([RewardSlot(slice(-1, 4), f)])
    assert env.reward_slots == []  # a refused assignment leaves the old one


def test_constants_are_not_sliced_when_their_size_equals_num_envs(env_factory):
    env = env_factory("ant", num_envs=8)  # the ant has 8 hinge joints
    shapes = []

    def f(state):
        shapes.append(tuple(state["dof_limit_lower"].shape))
        return state["progress"], {}

    env.set_reward_slots([RewardSlot(slice(0, 4), f), RewardSlot(slice(4, 8), f)])
    env.step(zeros_action(env))
    assert shapes == [(8,), (8,)]


# -- diverged worlds ----------------------------------------------------------------------------------
@pytest.mark.parametrize("task_name,joint", [("cartpole", 1), ("ant", 9)])
def test_nan_world_is_reset_counted_and_zero_reward(env_factory, task_name, joint):
    ref, env = (env_factory(task_name, num_envs=4, seed=1, reward="human") for _ in range(2))
    a = torch.rand(4, env.num_actions, generator=torch.Generator().manual_seed(0)) * 0.4 - 0.2
    env.sim.qpos[2, joint] = float("nan")
    _, ref_rew, _, _ = ref.step(a)
    obs, rew, dones, extras = env.step(a)
    assert extras["unstable"].tolist() == [False, False, True, False]
    assert dones.tolist() == [False, False, True, False]
    assert not extras["terminated"].any() and not extras["time_outs"].any()
    assert int(env.unstable_count) == 1
    assert rew[2] == 0 and ref_rew[2] != 0
    assert torch.isnan(extras["episode_metric"]).all()  # a diverged world did not finish an episode
    keep = torch.tensor([True, True, False, True])
    assert torch.equal(rew[keep], ref_rew[keep])
    _assert_rows_equal(_snapshot(ref), _snapshot(env), keep)
    assert torch.isfinite(env.sim.qpos).all() and env.episode_length_buf[2] == 0 and env.sim.time[2] == 0
    assert torch.isfinite(obs["policy"]).all()


def test_huge_velocity_is_unstable(env_factory):
    env = env_factory("ant", num_envs=4, reward="human")
    env.sim.qvel[1, 0] = 1e6
    _, rew, dones, extras = env.step(zeros_action(env))
    assert extras["unstable"].tolist() == [False, True, False, False]
    assert int(env.unstable_count) == 1 and rew[1] == 0 and dones[1]
    assert env.sim.qvel[1].abs().max() <= 0.1  # reset to the task's initial distribution


def test_constraint_overflow_is_detected_and_counted(env_factory, variant, capfd):
    """njmax=1 (the ant needs ~8 rows for its joint limits at qpos0): every world overflows every step."""
    env = env_factory(variant("ant", njmax=1), num_envs=4, reward="human")
    for step in range(1, 4):
        _, rew, dones, extras = env.step(zeros_action(env))
        assert extras["unstable"].all() and dones.all()
        assert (rew == 0).all() and torch.isnan(extras["episode_metric"]).all()
        assert int(env.unstable_count) == 4 * step
    assert "increase njmax" in capfd.readouterr().out  # MuJoCo Warp names the size to raise


def test_contact_overflow_is_detected_and_counted(env_factory, variant, capfd):
    env = env_factory(variant("ant", nconmax=1), num_envs=4)
    unstable = []
    for _ in range(6):  # the ant touches down after ~3 control steps
        _, _, _, extras = env.step(zeros_action(env))
        unstable.append(bool(extras["unstable"].any()))
    assert any(unstable) and int(env.unstable_count) > 0
    assert "nconmax" in capfd.readouterr().out


# -- state round trip ---------------------------------------------------------------------------------
def test_get_state_set_state_round_trip(env_factory, variant):
    """Save, step across an auto-reset, restore (with the generator), repeat: identical trajectories."""
    env = env_factory(variant("ant", episode_length=4), num_envs=4, reward="human")
    gen = torch.Generator().manual_seed(0)
    actions = [torch.rand(4, env.num_actions, generator=gen) * 2 - 1 for _ in range(8)]
    for a in actions[:2]:
        env.step(a)
    state, gstate = env.get_state(), env.generator.get_state()

    def run():
        out = []
        for a in actions[2:]:
            obs, rew, dones, extras = env.step(a)
            out.append((env.sim.qpos.clone(), obs["policy"].clone(), rew.clone(), dones.clone(),
                        extras["episode_metric"].clone()))
        return out

    first = run()
    assert any(d.any() for _, _, _, d, _ in first), "the segment should cross an auto-reset"
    env.set_state(state)
    env.generator.set_state(gstate)
    second = run()
    for x, y in zip(first, second):
        for u, v in zip(x, y):
            assert torch.equal(u, v) or torch.allclose(u, v, equal_nan=True, atol=0, rtol=0)
    assert set(state) >= {"sim/qpos", "sim/qvel", "episode_length_buf", "metric_sum", "actions",
                          "task/potentials", "task/prev_potentials", "task/target"}


# -- actions ------------------------------------------------------------------------------------------
def test_action_of_wrong_shape_names_the_expected_shape(env_factory):
    env = env_factory("cartpole", num_envs=4)
    with pytest.raises(ValueError, match=r"cartpole: actions must have shape \(4, 1\), got \(4,\)"):
        env.step(torch.zeros(4))
    with pytest.raises(ValueError, match=r"\(4, 1\), got \(3, 1\)"):
        env.step(torch.zeros(3, 1))


def test_nonfinite_actions_strict_raise(env_factory):
    env = env_factory("cartpole", num_envs=4, strict_actions=True)
    a = torch.zeros(4, 1)
    a[2, 0] = float("nan")
    a[3, 0] = float("inf")
    time_before = env.sim.time.clone()
    with pytest.raises(ValueError, match=r"non-finite actions in env slots \[2, 3\]"):
        env.step(a)
    assert torch.equal(env.sim.time, time_before)  # nothing was stepped


def test_nonfinite_actions_lenient_are_zeroed_and_counted(env_factory):
    env = env_factory("ant", num_envs=4)
    a = torch.full((4, env.num_actions), 0.5)
    a[1, 3] = float("nan")
    a[2, :] = float("-inf")
    a[3, 0] = 7.0  # finite but out of range: clipped, not counted
    env.step(a)
    assert int(env.nonfinite_action_count) == 2
    assert env.actions[1, 3] == 0 and (env.actions[1, torch.arange(8) != 3] == 0.5).all()
    assert (env.actions[2] == 0).all() and env.actions[3, 0] == 1.0
    assert torch.isfinite(env.sim.ctrl).all() and torch.isfinite(env.sim.qpos).all()
    assert torch.allclose(env.sim.ctrl, env.actions * env.action_scale)


@pytest.mark.parametrize(
    "task_name", ["cartpole", "ant", "humanoid", "ballbalance", "allegro_hand", "shadow_hand", "franka_cabinet"]
)
def test_env_step_has_no_host_round_trips(env_factory, task_name):
    """The hot loop stays on the device: a whole env step (physics, observations, task metric, human
    reward, termination, masked auto-reset) makes no host sync and no host-to-device copy."""
    env = env_factory(task_name, num_envs=4, reward="human")
    actions = torch.rand(4, env.num_actions) * 2 - 1
    env.step(actions)  # first step: lazily built constants may be made here
    with HostRoundTrips() as rec:
        for _ in range(3):
            env.step(actions)
    assert rec.seen == []


def test_a_task_function_of_the_wrong_shape_is_a_clear_error(variant, env_factory):
    """termination and task metric must be one value per world; anything else names the function."""
    bad_term = variant("cartpole", terminated=lambda env: torch.zeros(env.num_envs, 2, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"terminated must be a \(4,\) tensor, got \(4, 2\)"):
        env_factory(bad_term).step(torch.zeros(4, 1))
    bad_metric = variant("cartpole", task_metric=lambda env: 1.0)
    with pytest.raises(ValueError, match=r"task_metric must be a \(4,\) tensor, got float"):
        env_factory(bad_metric).step(torch.zeros(4, 1))


@wp.kernel
def _double_kernel(values: wp.array(dtype=float), out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = 2.0 * values[i]


def test_launch_kernel_checks_arguments_on_the_first_launch(env_factory):
    """A task's own kernel: a wrong dtype is refused at the first launch; later launches take the fast path."""
    env = env_factory("cartpole", num_envs=4)
    out = torch.zeros(4)
    with pytest.raises(RuntimeError, match="dtype"):
        env.launch_kernel(_double_kernel, torch.ones(4, dtype=torch.long), out)
    env.launch_kernel(_double_kernel, torch.arange(4.0), out)
    assert out.tolist() == [0.0, 2.0, 4.0, 6.0]
    env.launch_kernel(_double_kernel, torch.arange(4.0) + 1, out)  # descriptors only, same result
    assert out.tolist() == [2.0, 4.0, 6.0, 8.0]
