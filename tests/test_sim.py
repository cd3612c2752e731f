"""BatchedSim: physics parity with MuJoCo C, masked MuJoCo reset, instability detection, state round trip,
and the errors of ``load_mjcf`` / ``BatchedSim`` for bad or unsupported models."""

from __future__ import annotations

import logging

import mujoco
import mujoco_warp as mjw
import numpy as np
import pytest
import torch

from orso_warp.sim import BatchedSim, ModelError, PhysicsOptions, load_mjcf
from orso_warp.task import get_task


def _sim_and_model(task_name: str, num_envs: int, frame_skip: int | None = None):
    task = get_task(task_name)
    mjm = load_mjcf(task.mjcf, task.physics)
    fs = task.frame_skip if frame_skip is None else frame_skip
    sim = BatchedSim(mjm, num_envs, "cpu", frame_skip=fs, nconmax=task.nconmax, njmax=task.njmax)
    return task, mjm, sim


def _write_state(sim: BatchedSim, datas: list[mujoco.MjData]) -> None:
    sim.qpos.copy_(torch.tensor(np.stack([d.qpos for d in datas])))
    sim.qvel.copy_(torch.tensor(np.stack([d.qvel for d in datas])))
    sim.qacc_warmstart.copy_(torch.tensor(np.stack([d.qacc_warmstart for d in datas])))


def _rollout_compare(mjm, sim, datas, ctrls, frame_skip):
    """Step both with the same ctrl sequence; return the max |qpos| and |qvel| differences per step."""
    errs = []
    for c in ctrls:
        sim.ctrl.copy_(torch.tensor(c))
        sim.step()
        for i, d in enumerate(datas):
            d.ctrl[:] = c[i]
            for _ in range(frame_skip):
                mujoco.mj_step(mjm, d)
        qpos = np.stack([d.qpos for d in datas])
        qvel = np.stack([d.qvel for d in datas])
        errs.append((np.abs(sim.qpos.numpy() - qpos).max(), np.abs(sim.qvel.numpy() - qvel).max()))
    return np.array(errs)


@pytest.mark.parametrize(
    "task_name,steps,atol_qpos,atol_qvel",
    [
        ("cartpole", 20, 1e-5, 1e-4),  # 20 control steps = 40 physics steps, no contacts
        ("humanoid", 10, 1e-4, 1e-3),  # 10 control steps = 50 physics steps; one world starts with a foot contact
    ],
)
def test_parity_with_mujoco_c(task_name, steps, atol_qpos, atol_qvel):
    """Same state and ctrl in BatchedSim (float32) and mujoco.mj_step (float64) of the same loaded model."""
    n = 3
    task, mjm, sim = _sim_and_model(task_name, n)
    rng = np.random.default_rng(0)
    datas = [mujoco.MjData(mjm) for _ in range(n)]
    free = 7 if mjm.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE else 0
    for d in datas:
        d.qpos[free:] += rng.uniform(-0.1, 0.1, mjm.nq - free)
        d.qvel[:] = rng.uniform(-0.1, 0.1, mjm.nv)
        mujoco.mj_forward(mjm, d)
    _write_state(sim, datas)
    lo, hi = mjm.actuator_ctrlrange[:, 0], mjm.actuator_ctrlrange[:, 1]
    ctrls = rng.uniform(lo, hi, (steps, n, mjm.nu))
    errs = _rollout_compare(mjm, sim, datas, ctrls, task.frame_skip)
    # The trajectories really moved (the comparison is not of two frozen states).
    assert np.abs(np.stack([d.qvel for d in datas])).max() > 0.1
    assert errs[:, 0].max() < atol_qpos, errs
    assert errs[:, 1].max() < atol_qvel, errs


def test_parity_ant_flight_and_contact_detection():
    """Ant: float32 agreement of the state in flight; in floor contact, the same contacts.

    Measured (mujoco 4.0.1 / mujoco-warp 4.0.0): in flight the two agree to ~5e-7 in qpos. In floor
    contact, even a single step from an identical state can differ by up to ~0.4 m/s in qvel on the
    steps where an ankle capsule touches (independent of margin, warm start, solver iterations; the
    elliptic cone differs less), while other contact steps agree to ~1e-6. So in contact this test
    checks collision detection parity (which geoms touch, at what distance) and not the velocities.
    """
    n = 3
    _, mjm, sim = _sim_and_model("ant", n, frame_skip=1)
    rng = np.random.default_rng(0)
    datas = [mujoco.MjData(mjm) for _ in range(n)]
    for d in datas:
        d.qpos[7:] += rng.uniform(-0.1, 0.1, mjm.nq - 7)
        d.qvel[:] = rng.uniform(-0.1, 0.1, mjm.nv)
    _write_state(sim, datas)
    # Flight: the torso starts at 0.75 m and the legs touch down after ~15 physics steps.
    errs = _rollout_compare(mjm, sim, datas, rng.uniform(-1, 1, (10, n, mjm.nu)), 1)
    assert all(d.ncon == 0 for d in datas)
    assert errs[:, 0].max() < 1e-5 and errs[:, 1].max() < 1e-4, errs

    # Contact: settle on the floor in MuJoCo C, then take single steps from the same state.
    for d in datas:
        for _ in range(30):
            d.ctrl[:] = rng.uniform(-1, 1, mjm.nu)
            mujoco.mj_step(mjm, d)
    total = 0
    for _ in range(10):
        _write_state(sim, datas)
        _rollout_compare(mjm, sim, datas, [rng.uniform(-1, 1, (n, mjm.nu))], 1)
        # Both hold the contacts found at the start of that step.
        nacon = int(sim.d.nacon.numpy()[0])
        world = sim.d.contact.worldid.numpy()[:nacon]
        dist = sim.d.contact.dist.numpy()[:nacon]
        for i, d in enumerate(datas):
            assert (world == i).sum() == d.ncon
            np.testing.assert_allclose(np.sort(dist[world == i]), np.sort(d.contact.dist[: d.ncon]), atol=1e-5)
        total += nacon
    assert total >= 5, f"too few contacts in the contact segment to test anything: {total}"


def test_masked_reset_touches_only_masked_worlds():
    _, mjm, sim = _sim_and_model("ant", 4)
    for _ in range(3):
        sim.ctrl.copy_(torch.rand(4, mjm.nu) * 2 - 1)
        sim.step()
    before = {k: v.clone() for k, v in sim.get_state().items()}
    assert (before["time"] > 0).all()
    mask = torch.tensor([False, True, False, True])
    sim.reset_worlds(mask)
    qpos0 = torch.tensor(mjm.qpos0, dtype=torch.float32)
    for k in ("qpos", "qvel", "time", "ctrl", "act", "qacc_warmstart"):
        assert torch.equal(getattr(sim, k)[~mask], before[k][~mask]), k
    assert torch.equal(sim.qpos[mask], qpos0.expand(2, -1))
    assert (sim.qvel[mask] == 0).all() and (sim.time[mask] == 0).all() and (sim.ctrl[mask] == 0).all()


def test_reset_clears_overflow_and_unstable_worlds_flags_each_cause():
    task = get_task("ant")
    mjm = load_mjcf(task.mjcf, task.physics)
    sim = BatchedSim(mjm, 4, "cpu", frame_skip=1, nconmax=task.nconmax, njmax=1)  # ant needs ~8 rows at qpos0
    assert not sim.unstable_worlds().any()
    sim.step()
    assert ((sim.overflow & int(mjw.OverflowType.NEFC)) != 0).all()
    assert sim.unstable_worlds().all()
    sim.reset_worlds(torch.tensor([True, False, False, False]))
    assert sim.overflow[0] == 0 and (sim.overflow[1:] != 0).all()

    _, _, sim = _sim_and_model("cartpole", 4)
    sim.qpos[1, 0] = float("nan")
    sim.qvel[2, 1] = 1e5  # beyond the default max_abs_qvel=1e4
    sim.qvel[3, 1] = float("inf")
    assert sim.unstable_worlds().tolist() == [False, True, True, True]
    assert sim.unstable_worlds(max_abs_qvel=1e6).tolist() == [False, True, False, True]


def test_get_state_set_state_round_trip():
    _, mjm, sim = _sim_and_model("ant", 4)
    gen = torch.Generator().manual_seed(0)
    ctrls = [torch.rand(4, mjm.nu, generator=gen) * 2 - 1 for _ in range(6)]
    for c in ctrls[:3]:
        sim.ctrl.copy_(c)
        sim.step()
    state = sim.get_state()
    traj = []
    for c in ctrls[3:]:
        sim.ctrl.copy_(c)
        sim.step()
        traj.append(sim.qpos.clone())
    xpos_end = sim.xpos.clone()
    sim.set_state(state)
    assert torch.equal(sim.qpos, state["qpos"])
    for c, q in zip(ctrls[3:], traj):
        sim.ctrl.copy_(c)
        sim.step()
        assert torch.equal(sim.qpos, q)
    assert torch.equal(sim.xpos, xpos_end)
    # The state is a copy, not a view: stepping did not change it.
    assert not torch.equal(state["qpos"], sim.qpos)


def test_set_state_refreshes_kinematics():
    _, _, sim = _sim_and_model("ant", 2)
    state = sim.get_state()
    state["qpos"][:, 0] += 1.5  # move the root 1.5 m along x
    sim.set_state(state)
    torso = sim.body_id("torso")
    assert torch.allclose(sim.xpos[:, torso], sim.qpos[:, :3], atol=1e-6)


def test_constructor_arguments_are_checked():
    mjm = load_mjcf(get_task("cartpole").mjcf)
    with pytest.raises(ValueError, match="num_envs must be >= 1"):
        BatchedSim(mjm, 0, "cpu")
    with pytest.raises(ValueError, match="frame_skip must be >= 1"):
        BatchedSim(mjm, 2, "cpu", frame_skip=0)
    with pytest.raises(ValueError, match="device must be"):
        BatchedSim(mjm, 2, "tpu")
    sim = BatchedSim(mjm, 2, "cpu", frame_skip=3)
    assert sim.dt == pytest.approx(3 * mjm.opt.timestep)
    with pytest.raises(KeyError, match="no body named 'nope'"):
        sim.body_id("nope")
    with pytest.raises(KeyError, match="no joint named 'nope'"):
        sim.joint_qpos_adr("nope")
    assert sim.joint_qpos_adr("hinge") == 1


# -- bad models -------------------------------------------------------------------------------------
PENDULUM = """<mujoco model="p">
  <option {option}>{flags}</option>
  <worldbody>
    <body name="pole"><joint name="hinge" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.03" contype="0" conaffinity="0"/></body>
  </worldbody>
  <actuator><motor joint="hinge" ctrlrange="-1 1"/></actuator>
</mujoco>
"""


def _xml(tmp_path, option: str = "", flags: str = "", name: str = "p.xml"):
    path = tmp_path / name
    path.write_text(PENDULUM.format(option=option, flags=flags))
    return path


def test_missing_mjcf_names_the_path(tmp_path):
    path = tmp_path / "nowhere" / "robot.xml"
    with pytest.raises(ModelError, match="not found") as e:
        load_mjcf(path)
    assert str(path) in str(e.value)


def test_malformed_mjcf_names_the_file(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text('<mujoco model="broken"><worldbody><body name="b"><geom type="sphere" size="0.1"/></worldbody>')
    with pytest.raises(ModelError, match="malformed MJCF") as e:
        load_mjcf(path)
    assert "broken.xml" in str(e.value)
    path.write_text('<mujoco><worldbody><geom type="not_a_shape" size="0.1"/></worldbody></mujoco>')
    with pytest.raises(ModelError, match="malformed MJCF.*broken.xml"):
        load_mjcf(path)


def test_pgs_and_noslip_are_replaced_with_a_warning(tmp_path, caplog):
    path = _xml(tmp_path, option='solver="PGS" noslip_iterations="3"', name="pgs.xml")
    with caplog.at_level(logging.WARNING, logger="orso_warp.sim"):
        mjm = load_mjcf(path)
    assert mjm.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert mjm.opt.noslip_iterations == 0
    text = caplog.text
    assert "pgs.xml" in text and "PGS" in text and "Newton" in text and "noslip" in text
    # ... and an override to PGS is replaced the same way.
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="orso_warp.sim"):
        mjm = load_mjcf(_xml(tmp_path), PhysicsOptions(solver="cg"))
    assert mjm.opt.solver == mujoco.mjtSolver.mjSOL_CG and caplog.text == ""


def test_physics_overrides_apply_and_unknown_values_are_refused(tmp_path):
    path = _xml(tmp_path)
    mjm = load_mjcf(path, PhysicsOptions(timestep=0.005, integrator="implicitfast", solver="cg", cone="elliptic",
                                         iterations=7, ls_iterations=3))
    assert mjm.opt.timestep == 0.005
    assert mjm.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert mjm.opt.solver == mujoco.mjtSolver.mjSOL_CG
    assert mjm.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert (mjm.opt.iterations, mjm.opt.ls_iterations) == (7, 3)
    with pytest.raises(ModelError, match=r"unknown integrator 'rk5'.*euler"):
        load_mjcf(path, PhysicsOptions(integrator="rk5"))
    with pytest.raises(ModelError, match="unknown solver 'pgs'"):  # PGS is not offered as an override
        load_mjcf(path, PhysicsOptions(solver="pgs"))


def test_feature_mujoco_warp_cannot_run_is_a_model_error(tmp_path):
    # The forward-inverse comparison flag is not implemented by MuJoCo Warp: put_model refuses it.
    mjm = load_mjcf(_xml(tmp_path, flags='<flag fwdinv="enable"/>'))
    with pytest.raises(ModelError, match="MuJoCo Warp cannot run.*FWDINV"):
        BatchedSim(mjm, 2, "cpu")


def test_put_model_value_error_is_a_model_error(tmp_path):
    mjm = load_mjcf(_xml(tmp_path, option='solver="CG"', flags='<flag sleep="enable"/>'))
    with pytest.raises(ModelError, match="MuJoCo Warp cannot run"):
        BatchedSim(mjm, 2, "cpu")
