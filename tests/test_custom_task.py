"""Tasks defined in files outside the package, registered and used end to end: the test pendulum
(tests/custom_task/) and the guide's reacher (docs/custom-tasks.md, docs/reacher2d/)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import orso_warp
from orso_warp.candidates import load_candidate_file
from orso_warp.env import RewardSlot
from orso_warp.task import get_task, load_task_file

ROOT = Path(__file__).resolve().parent.parent
TASK_FILE = Path(__file__).parent / "custom_task" / "task.py"
GYM_ID = "orso_warp/TestPendulum-v0"  # gym_ids.gym_id("test_pendulum")
GUIDE_TASK = ROOT / "docs" / "reacher2d" / "reacher.py"


@pytest.fixture(scope="module")
def task():
    return load_task_file(TASK_FILE)


def test_task_file_registers_its_task(task):
    assert task.name == "test_pendulum"
    assert get_task("test_pendulum") is task
    assert get_task(str(TASK_FILE)).name == "test_pendulum"  # a .py path works as a task name too
    assert task.mjcf.is_file() and task.human_reward.is_file()
    assert "task_metric" in task.reward_state_doc  # added by Task for every task


def test_task_file_without_task_is_refused(tmp_path):
    bad = tmp_path / "not_a_task.py"
    bad.write_text("X = 1\n")
    with pytest.raises(ValueError, match="does not define a module-level TASK"):
        load_task_file(bad)


def test_custom_task_end_to_end(task):
    env = orso_warp.make_env("test_pendulum", num_envs=6, device="cpu", seed=0)
    assert env.num_actions == 1 and env.dt == pytest.approx(0.02)
    human = load_candidate_file(task.human_reward)
    env.set_reward_slots([RewardSlot(slice(0, 6), human.fn, human.name)])
    obs = env.get_observations()["policy"]
    assert obs.shape == (6, 3) and torch.allclose(obs[:, 0] ** 2 + obs[:, 1] ** 2, torch.ones(6))
    assert (env.sim.qpos.abs() <= 0.2).all()
    gen = torch.Generator().manual_seed(0)
    for _ in range(10):
        obs, rew, dones, extras = env.step(torch.rand(6, 1, generator=gen) * 0.2 - 0.1)
        assert obs["policy"].shape == (6, 3) and torch.isfinite(obs["policy"]).all()
        assert torch.isfinite(rew).all() and not dones.any()
    state = env.reward_state
    assert set(state) == set(task.reward_state_doc)
    assert (rew > 0.5).all()  # near upright: cos(angle) minus small costs
    # The motor acts: a full push accelerates the pendulum compared with none.
    a, b = env.get_state(), env.generator.get_state()
    env.step(torch.zeros(6, 1))
    still = env.sim.qvel.clone()
    env.set_state(a)
    env.generator.set_state(b)
    env.step(torch.ones(6, 1))
    assert (env.sim.qvel > still).all()
    # Termination: beyond 1 rad the pendulum has fallen; the human reward gives -1 there.
    env.sim.qpos[3, 0] = 1.5
    _, rew, dones, extras = env.step(torch.zeros(6, 1))
    assert extras["terminated"].tolist() == [i == 3 for i in range(6)] and rew[3] == -1.0
    assert torch.isfinite(extras["episode_metric"]).tolist() == dones.tolist()
    metric = float(extras["episode_metric"][3])
    assert 0.0 < metric < 1.0  # mean cos(angle): about 1 while upright, cos(~1.5) on the last step
    assert env.buffers["upright_steps"][3] == 0 and (env.buffers["upright_steps"][torch.arange(6) != 3] > 0).all()


def test_custom_task_time_out(task):
    env = orso_warp.make_env("test_pendulum", num_envs=2, device="cpu")
    for step in range(1, task.episode_length + 1):
        env.sim.qpos.zero_()  # hold it upright
        env.sim.qvel.zero_()
        _, _, dones, extras = env.step(torch.zeros(2, 1))
        assert dones.all() == (step == task.episode_length)
    assert extras["time_outs"].all() and not extras["terminated"].any()
    assert extras["episode_metric"].tolist() == pytest.approx([1.0, 1.0], abs=1e-4)


def test_custom_task_through_gymnasium(task):
    assert gym.registry[GYM_ID].kwargs == {"task": "test_pendulum"}  # registered with the task
    env = gym.make(GYM_ID, num_envs=4, device="cpu")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 3) and env.action_space.shape == (4, 1)
    obs, rew, terminated, truncated, info = env.step(np.zeros((4, 1), dtype=np.float32))
    assert obs.shape == (4, 3) and rew.shape == (4,) and torch.isfinite(rew).all()
    assert not (terminated | truncated).any()
    env.close()


# -- the guide's task (docs/custom-tasks.md) ---------------------------------------------------------


@pytest.fixture(scope="module")
def reacher():
    return load_task_file(GUIDE_TASK)


def test_guide_task_loads_once_and_is_a_gymnasium_env(reacher):
    assert load_task_file(GUIDE_TASK) is reacher  # a file loaded again: not imported again
    assert get_task(str(GUIDE_TASK)) is reacher and get_task("reacher2d") is reacher
    # Imported a second time as another module (the file registers its own TASK at import): no error.
    import importlib.util

    spec = importlib.util.spec_from_file_location("reacher_again", GUIDE_TASK)
    spec.loader.exec_module(importlib.util.module_from_spec(spec))
    assert orso_warp.task.gym_id("reacher2d") == "orso_warp/Reacher2d-v0"
    env = gym.make("orso_warp/Reacher2d-v0", num_envs=4, device="cpu")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 10) and env.action_space.shape == (4, 2)
    for _ in range(3):
        obs, rew, terminated, truncated, info = env.step(np.zeros((4, 2), dtype=np.float32))
    assert torch.isfinite(rew).all() and (rew < 0).all()  # the human reward: minus the distance
    assert torch.isnan(info["episode_metric"]).all()  # no episode has ended yet
    env.close()


def test_another_task_under_a_taken_name_names_both_files(reacher, tmp_path):
    other = tmp_path / "reacher_v2.py"
    shutil.copytree(GUIDE_TASK.parent, tmp_path, dirs_exist_ok=True)
    other.write_text(GUIDE_TASK.read_text().replace("keep it there", "keep it there, version 2"))
    with pytest.raises(ValueError, match=rf"'reacher2d' is already registered \(from {re.escape(str(GUIDE_TASK))}\); "
                                         rf"{re.escape(str(other))} defines another one"):
        load_task_file(other)
    assert get_task("reacher2d") is reacher


def test_make_env_with_a_reward(reacher):
    rewards = GUIDE_TASK.parent / "rewards"
    zero = torch.zeros(6, 2)
    env = orso_warp.make_env("reacher2d", num_envs=6, device="cpu", reward=rewards / "human.py")
    _, rew, _, _ = env.step(zero)
    assert torch.allclose(rew, -env.reward_state["distance"])  # zero actions: no action cost
    assert set(env.reward_state) == set(reacher.reward_state_doc)  # every entry documented, nothing more
    env = orso_warp.make_env("reacher2d", num_envs=6, device="cpu", reward=lambda s: (s["distance"], {}))
    _, rew, _, _ = env.step(zero)
    assert torch.allclose(rew, env.reward_state["distance"])
    env = orso_warp.make_env("reacher2d", num_envs=10, device="cpu", reward=rewards)  # a candidate set: 5 blocks
    assert [(s.name, s.block.start, s.block.stop) for s in env.reward_slots] == [
        ("action_cost_only", 0, 2), ("far_seeker", 2, 4), ("human", 4, 6), ("near_exp", 6, 8), ("spin", 8, 10)]
    _, rew, _, _ = env.step(torch.zeros(10, 2))
    assert (rew[:2] == 0).all() and torch.allclose(rew[2:4], env.reward_state["distance"][2:4])
    with pytest.warns(UserWarning, match="reacher2d env stepped without a reward"):
        orso_warp.make_env("reacher2d", num_envs=2, device="cpu").step(torch.zeros(2, 2))


def test_readme_example_is_an_excerpt_of_the_guide_task():
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Your own task"):]
    block = section[section.index("```python\n") + len("```python\n"):section.index("```\n")]
    lines = [ln for ln in block.splitlines() if ln.strip() and ln.strip() != "..."]
    source = GUIDE_TASK.read_text().splitlines()
    positions = [source.index(ln) for ln in lines]  # every line is the file's, in the file's order
    assert positions == sorted(positions) and len(lines) > 20


def test_run_copy_of_a_task_holds_every_file_its_mjcf_names(reacher, tmp_path):
    """copy_task follows <include> and the compiler's meshdir: the copy loads in MuJoCo with the original gone."""
    import dataclasses

    from orso_warp.sim import load_mjcf
    from orso_warp.task_copy import copy_task, mjcf_files

    src = tmp_path / "src"
    for sub in ("assets/meshes", "parts", "rewards"):
        (src / sub).mkdir(parents=True)
    (src / "assets" / "meshes" / "tet.obj").write_text(
        "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    (src / "parts" / "arm.xml").write_text('<mujoco><worldbody><body name="arm"><joint name="hinge" type="hinge"/>'
                                           '<geom type="mesh" mesh="tet"/></body></worldbody></mujoco>')
    (src / "model.xml").write_text('<mujoco><compiler meshdir="assets/meshes"/><asset><mesh name="tet" file="tet.obj"/>'
                                   '</asset><include file="parts/arm.xml"/></mujoco>')
    shutil.copy(reacher.human_reward, src / "rewards" / "human.py")
    (src / "task.py").write_text("# the task file itself: copied as it is\n")
    task = dataclasses.replace(reacher, name="copy_test", mjcf=src / "model.xml", human_reward=src / "rewards" / "human.py")
    rel = {"model.xml", "parts/arm.xml", "assets/meshes/tet.obj"}
    assert {str(f.relative_to(src)) for f in mjcf_files(task.mjcf)} == rel

    entries = copy_task(tmp_path / "run", task, str(src / "task.py"))
    assert entries == {"task": str(src / "task.py"), "task_copy": "task/task.py"}
    shutil.rmtree(src)
    copied = tmp_path / "run" / "task"
    assert {str(f.relative_to(copied)) for f in copied.rglob("*") if f.is_file()} == rel | {"task.py", "rewards/human.py"}
    mjm = load_mjcf(copied / "model.xml")
    assert (mjm.nbody, mjm.nmesh, mjm.njnt) == (2, 1, 1)


def _guide_table(heading: str) -> list[list[str]]:
    """The rows (cells) of the first table under ``heading`` in docs/custom-tasks.md."""
    guide = (ROOT / "docs" / "custom-tasks.md").read_text()
    section = guide[guide.index(heading):].split("\n## ", 1)[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("| ") and not ln.startswith("|---")]
    return [[c.strip() for c in row.strip("|").split(" | ")] for row in rows[1:]]  # the header row left out


def test_guide_lists_every_task_field():
    import dataclasses

    listed = {name for cells in _guide_table("## 2. The `Task`") for name in re.findall(r"`(\w+)", cells[0])}
    assert listed == {f.name for f in dataclasses.fields(orso_warp.Task)}


def test_guide_env_attributes_exist_with_their_shapes(reacher):
    """Every env attribute the guide's table names is on a real env; those documented (N, ...) have N rows."""
    n = 3
    env = orso_warp.make_env("reacher2d", num_envs=n, device="cpu", reward="human")
    env.step(torch.zeros(n, env.num_actions))
    rows = _guide_table("## 3. What a task function may read and write")
    assert len(rows) > 10
    for cells in rows:
        names, shapes = re.findall(r"`env\.([\w.]+)", cells[0]), re.findall(r"`\(([^`]*)\)`", cells[1])
        assert names, cells
        for i, name in enumerate(names):
            value = env
            for part in name.split("."):
                value = getattr(value, part)  # AttributeError: the guide names what the env does not have
            if isinstance(value, torch.Tensor) and i < len(shapes) and shapes[i].startswith("N"):
                assert value.shape[0] == n and value.dim() == len([d for d in shapes[i].split(",") if d.strip()]), (name, shapes[i])
    assert env.sim.body_id("fingertip") > 0 and env.sim.joint_qpos_adr("joint1") == 1


def test_train_record_and_resume_from_other_folders(reacher, tmp_path, monkeypatch):
    """A run of a file task works from any working folder, even after the task file moved: it keeps a copy."""
    from orso_warp.cli import main

    shutil.copytree(GUIDE_TASK.parent, tmp_path / "src" / "reacher2d")
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
    monkeypatch.chdir(tmp_path / "a")
    run = tmp_path / "a" / "runs" / "reacher"
    main(["train", "--task", "../src/reacher2d/reacher.py", "--num-envs", "10", "--n-iters", "3", "--budget", "1",
          "--iters-per-step", "1", "--ppo.num-steps-per-env", "8", "--device", "cpu", "--no-progress",
          "--validation-envs", "5", "--validation-steps", "5", "--eval-episodes", "2", "--preset", "gpu",
          "--stop-after-s", "0.01", "--run-dir", "runs/reacher"])  # stops after its first selection step
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["task"] == str(tmp_path / "src" / "reacher2d" / "reacher.py") and cfg["task_copy"] == "task/reacher.py"
    for f in ("reacher.py", "reacher.xml", "rewards/human.py"):
        assert (run / "task" / f).read_bytes() == (GUIDE_TASK.parent / f).read_bytes()
    assert len((run / "history.jsonl").read_text().splitlines()) == 1

    (tmp_path / "src").rename(tmp_path / "moved")
    monkeypatch.chdir(tmp_path / "b")
    for _ in range(3):  # each resume stops after one more step (--stop-after-s is in the run's config)
        if not (run / "summary.json").exists():
            main(["train", "--resume", str(run)])
    assert len((run / "history.jsonl").read_text().splitlines()) == 3
    summary = json.loads((run / "summary.json").read_text())
    assert summary["task"] == "reacher2d" and summary["best_candidate"] in {c.stem for c in (run / "candidates").glob("*.py")}
    recorded = sorted((run / "episodes").glob("*.mcap"))
    assert len(recorded) == 1  # the best arm's first episode, written when the run ended
    with pytest.raises(SystemExit):  # it is there: record does not overwrite it without --overwrite
        main(["record", str(run), "--episodes", "2", "--device", "cpu"])
    main(["record", str(run), "--episodes", "2", "--device", "cpu", "--overwrite"])
    assert len(list((run / "episodes").glob("*.mcap"))) == 2
    main(["export", str(run), "--format", "torchscript"])
    (meta,) = [json.loads(p.read_text()) for p in (run / "export").glob("*.json")]
    assert meta["task"]["source"] == str(run / "task" / "reacher.py")  # what play loads
    main(["play", str(run), "--episodes", "1", "--device", "cpu"])
