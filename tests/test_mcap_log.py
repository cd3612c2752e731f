"""Episode and timeline MCAP files read back with ``mcap``: schemas, counts, times, poses, structure, kills."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader

from orso_warp.mcap_log import (
    foxglove_layout,
    scene_update_from_model,
    write_episode,
    write_timeline,
)
from orso_warp.mcap_read import read_mcap, read_metadata, validate_mcap

ROOT = Path(__file__).resolve().parents[1]
ANT_XML = ROOT / "envs" / "ant" / "ant.xml"

SHAPES_XML = """
<mujoco>
  <asset>
    <mesh name="tet" vertex="0 0 0  1 0 0  0 1 0  0 0 1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1"/>
    <body name="box" pos="0 0 1">
      <freejoint/>
      <geom type="box" size="0.1 0.2 0.3" pos="0.1 0 0" euler="0 0 90"/>
      <geom type="sphere" size="0.5" group="3"/>
      <geom type="sphere" size="0.5" rgba="1 0 0 0"/>
      <body pos="1 0 0">
        <joint type="hinge" axis="0 0 1"/>
        <geom type="sphere" size="0.25" rgba="1 0 0 1"/>
        <geom type="capsule" size="0.05 0.4"/>
        <geom type="cylinder" size="0.1 0.3" pos="0 0 0.5"/>
        <geom type="ellipsoid" size="0.1 0.2 0.3"/>
        <geom type="mesh" mesh="tet"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def rollout(mjm: mujoco.MjModel, steps: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """C MuJoCo rollout under random controls: times (T,), xpos (T, nbody, 3), xquat (T, nbody, 4), ctrl (T, nu)."""
    d = mujoco.MjData(mjm)
    rng = np.random.default_rng(seed)
    times, xpos, xquat = np.zeros(steps), np.zeros((steps, mjm.nbody, 3)), np.zeros((steps, mjm.nbody, 4))
    ctrl = rng.uniform(-1, 1, size=(steps, mjm.nu))
    for t in range(steps):
        d.ctrl[:] = ctrl[t]
        mujoco.mj_step(mjm, d)
        times[t], xpos[t], xquat[t] = d.time, d.xpos, d.xquat
    return times, xpos, xquat, ctrl


def stamp_ns(ts) -> int:
    return ts.seconds * 1_000_000_000 + ts.nanos


def test_scene_covers_every_visible_geom_type(tmp_path):
    mjm = mujoco.MjModel.from_xml_string(SHAPES_XML)
    assert scene_update_from_model(mjm).encode()  # the SDK's objects have no getters: read the file back
    times, xpos, xquat, _ = rollout(mjm, 3)
    (_, scene), = read_mcap(write_episode(tmp_path / "s.mcap", mjm, times, xpos, xquat))["/scene"]
    entities = {e.id: e for e in scene.entities}
    # geoms 2 (group 3) and 3 (alpha 0) are hidden
    assert sorted(entities) == sorted(f"geom{g}" for g in (0, 1, 4, 5, 6, 7, 8))
    assert all(e.frame_locked for e in entities.values())
    assert entities["geom0"].frame_id == "world" and entities["geom1"].frame_id == "box"
    assert entities["geom4"].frame_id == "body2"  # unnamed body

    plane = entities["geom0"].cubes[0]
    assert plane.size.x > 10 and plane.size.z < 0.01 and plane.pose.orientation.w == 1
    box = entities["geom1"].cubes[0]
    assert (box.size.x, box.size.y, box.size.z) == pytest.approx((0.2, 0.4, 0.6))
    q = mjm.geom_quat[1]
    o = box.pose.orientation
    assert (o.w, o.x, o.y, o.z) == pytest.approx(tuple(q)) and o.z == pytest.approx(np.sqrt(0.5))
    assert box.pose.position.x == pytest.approx(0.1)
    sphere = entities["geom4"].spheres[0]
    assert sphere.size.x == pytest.approx(0.5) and sphere.color.r == 1 and sphere.color.a == 1

    capsule = entities["geom5"]
    assert len(capsule.cylinders) == 1 and len(capsule.spheres) == 2
    c = capsule.cylinders[0]
    assert (c.size.x, c.size.z, c.bottom_scale, c.top_scale) == pytest.approx((0.1, 0.8, 1.0, 1.0))
    assert sorted(s.pose.position.z for s in capsule.spheres) == pytest.approx([-0.4, 0.4])
    cyl = entities["geom6"].cylinders[0]
    assert (cyl.size.x, cyl.size.y, cyl.size.z, cyl.top_scale) == pytest.approx((0.2, 0.2, 0.6, 1.0))
    ell = entities["geom7"].spheres[0]
    assert (ell.size.x, ell.size.y, ell.size.z) == pytest.approx((0.2, 0.4, 0.6))
    tri = entities["geom8"].triangles[0]
    m = mjm.geom_dataid[8]
    assert len(tri.points) == mjm.mesh_vertnum[m] and len(tri.indices) == 3 * mjm.mesh_facenum[m]
    assert max(tri.indices) < len(tri.points)


@pytest.fixture(scope="module")
def ant_episode(tmp_path_factory):
    mjm = mujoco.MjModel.from_xml_path(str(ANT_XML))
    times, xpos, xquat, ctrl = rollout(mjm, 150)
    n = len(times)
    rng = np.random.default_rng(1)
    reward = {"total": rng.normal(size=n), "progress": rng.normal(size=n), "ctrl_cost": -np.square(ctrl).sum(1)}
    reward["progress"][3] = np.nan
    channels = {
        "/action": {"action": ctrl},
        "/reward": reward,
        "/task_metric": {"value": xpos[:, 1, 0]},
        "/events": {"terminated": np.arange(n) == n - 1, "reason": np.array(["running"] * (n - 1) + ["fell"])},
    }
    meta = {"task": "ant", "arm": "2", "candidate_code": "def compute_reward(s):\n    return s.x", "config": "{}"}
    path = write_episode(tmp_path_factory.mktemp("ep") / "ep0.mcap", mjm, times, xpos, xquat, channels, meta)
    return path, mjm, times, xpos, xquat, channels, meta


def test_episode_structure_schemas_and_counts(ant_episode):
    path, _, times, *_ = ant_episode
    assert path.exists() and not path.with_suffix(".mcap.tmp").exists()
    n = len(times)
    counts = validate_mcap(path)
    assert counts == {"/scene": 1, "/tf": n, "/action": n, "/reward": n, "/task_metric": n, "/events": n}

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    by_topic = {c.topic: (c, summary.schemas[c.schema_id]) for c in summary.channels.values()}
    assert by_topic["/scene"][1].name == "foxglove.SceneUpdate"
    assert by_topic["/tf"][1].name == "foxglove.FrameTransforms"
    assert by_topic["/tf"][0].message_encoding == "protobuf"
    assert by_topic["/reward"][0].message_encoding == "json" and by_topic["/reward"][1].encoding == "jsonschema"
    schema = json.loads(by_topic["/reward"][1].data)
    assert set(schema["properties"]) == {"total", "progress", "ctrl_cost"}
    assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}


def test_episode_times_poses_and_json(ant_episode):
    path, mjm, times, xpos, xquat, channels, meta = ant_episode
    data = read_mcap(path)
    t_ns = np.round(times * 1e9).astype(np.int64)
    for topic in ("/tf", "/action", "/reward", "/task_metric", "/events"):
        log_times = [t for t, _ in data[topic]]
        assert log_times == t_ns.tolist(), topic
    assert np.all(np.diff(t_ns) > 0)
    (t_scene, scene), = data["/scene"]
    assert t_scene == t_ns[0] and len(scene.entities) == 14

    names = [mjm.body(i).name or f"body{i}" for i in range(1, mjm.nbody)]
    for t in (0, 1, 77, len(times) - 1):
        log_time, msg = data["/tf"][t]
        assert [tf.child_frame_id for tf in msg.transforms] == names
        assert all(tf.parent_frame_id == "world" and stamp_ns(tf.timestamp) == log_time for tf in msg.transforms)
        pos = np.array([[tf.translation.x, tf.translation.y, tf.translation.z] for tf in msg.transforms])
        quat = np.array([[tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z] for tf in msg.transforms])
        np.testing.assert_array_equal(pos, xpos[t, 1:])
        np.testing.assert_array_equal(quat, xquat[t, 1:])

    _, rew = data["/reward"][10]
    assert rew == pytest.approx({k: v[10] for k, v in channels["/reward"].items()})
    assert data["/reward"][3][1]["progress"] is None  # NaN is not JSON: written as null
    assert data["/action"][5][1]["action"] == pytest.approx(channels["/action"]["action"][5].tolist())
    assert data["/events"][-1][1] == {"terminated": True, "reason": "fell"}
    assert read_metadata(path) == {"orso": meta}


def test_validate_rejects_truncated_and_corrupted(ant_episode, tmp_path):
    raw = ant_episode[0].read_bytes()
    (tmp_path / "cut.mcap").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError):
        validate_mcap(tmp_path / "cut.mcap")
    bad = bytearray(raw)
    bad[len(raw) // 3] ^= 0xFF  # inside a compressed chunk
    (tmp_path / "bad.mcap").write_bytes(bytes(bad))
    with pytest.raises(ValueError):
        validate_mcap(tmp_path / "bad.mcap")


def test_write_episode_rejects_bad_input(tmp_path):
    mjm = mujoco.MjModel.from_xml_string(SHAPES_XML)
    times, xpos, xquat, _ = rollout(mjm, 5)
    with pytest.raises(ValueError):
        write_episode(tmp_path / "a.mcap", mjm, times[::-1], xpos, xquat, {})
    with pytest.raises(ValueError):
        write_episode(tmp_path / "b.mcap", mjm, times, xpos[:, 1:], xquat, {})
    with pytest.raises(ValueError):
        write_episode(tmp_path / "c.mcap", mjm, times, xpos, xquat, {"/reward": {"total": np.zeros(4)}})
    assert not list(tmp_path.iterdir())


def selection_record(k: int) -> dict:
    return {"allocation": [k % 3, 1, 0], "estimates": [0.1 * k, 0.2, float(k)], "pulls": [k, 1, 0],
            "selector": {"name": "d3rb", "d_hat": [1.0, 2.0, 3.0], "balancing_potential": [k, k, k]}}


def test_timeline_rewrites_and_resumes(tmp_path):
    path = tmp_path / "timeline.mcap"
    meta = {"task": "ant", "selector": "d3rb"}
    records = []
    for k in range(5):  # the run logger rewrites the whole file from its history after every step
        records.append({"step": k, "env_steps": 4096 * (k + 1), **selection_record(k)})
        write_timeline(path, records, meta)
        assert validate_mcap(path) == {"/selection": k + 1}
    # a run resumed from the checkpoint of step 3 keeps rows 0-2 and redoes step 3
    write_timeline(path, records[:3] + [{"step": 3, "env_steps": 999, **selection_record(30)}], meta)
    msgs = read_mcap(path)["/selection"]
    assert [t for t, _ in msgs] == [0, 1_000_000_000, 2_000_000_000, 3_000_000_000]
    assert [m["step"] for _, m in msgs] == [0, 1, 2, 3]
    assert msgs[3][1]["env_steps"] == 999 and msgs[3][1]["pulls"] == [30, 1, 0]
    assert msgs[1][1]["selector"]["d_hat"] == [1.0, 2.0, 3.0]
    assert read_metadata(path) == {"orso": {"task": "ant", "selector": "d3rb"}}
    with pytest.raises(ValueError):
        write_timeline(tmp_path / "t2.mcap", [{"step": 1, "env_steps": 0}, {"step": 1, "env_steps": 0}])


CHILD = """
import sys, numpy as np, mujoco
from pathlib import Path
from orso_warp.mcap_log import write_episode, write_timeline
out = Path(sys.argv[1])
mjm = mujoco.MjModel.from_xml_path(sys.argv[2])
n = 3000
rng = np.random.default_rng(0)
xpos, xquat = rng.normal(size=(n, mjm.nbody, 3)), rng.normal(size=(n, mjm.nbody, 4))
for i in range(1000):
    write_timeline(out / "timeline.mcap", [{"step": j, "env_steps": 100 * j, "pulls": [j]} for j in range(i + 1)])
    print(f"start {i}", flush=True)
    write_episode(out / f"ep{i}.mcap", mjm, np.arange(n) * 0.01, xpos, xquat, {"/reward": {"total": np.ones(n)}})
"""


def test_killed_writer_leaves_finished_episodes_intact(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path), str(ANT_XML)], stdout=subprocess.PIPE,
                            text=True, env=env)
    try:
        deadline = time.monotonic() + 60
        for line in proc.stdout:  # episode 2 has started: episodes 0 and 1 are finished
            if line.strip() == "start 2" or time.monotonic() > deadline:
                break
        time.sleep(0.05)  # an episode takes ~0.3 s: the kill lands while ep2 is being written
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    episodes = sorted(p.name for p in tmp_path.glob("*.mcap") if p.name.startswith("ep"))
    assert episodes == ["ep0.mcap", "ep1.mcap"]
    for name in episodes:
        assert validate_mcap(tmp_path / name) == {"/scene": 1, "/tf": 3000, "/reward": 3000}
    assert [m["step"] for _, m in read_mcap(tmp_path / "timeline.mcap")["/selection"]] == [0, 1, 2]


def test_layout_file_matches_generator():
    layout = json.loads((ROOT / "experiments/foxglove_layout.json").read_text())
    assert layout == foxglove_layout()
    panels = layout["configById"]
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert three_d["followTf"] == "torso" and "/scene" in three_d["topics"]
    paths = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    assert "/reward.total" in paths and "/task_metric.value" in paths
    assert any(p.startswith("/selection.") for p in paths)

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
