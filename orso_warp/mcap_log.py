"""Episodes and the training timeline as MCAP files for Foxglove, in Foxglove's own schemas.

An episode file holds:

* ``/scene``: one ``foxglove.SceneUpdate`` at the first step's time, one frame-locked ``SceneEntity`` per
  visible geom (``geom_group <= 2`` and alpha > 0). The entity's ``frame_id`` is its body's name, its
  primitives are posed in that body's frame, so the scene is written once and moves with the transforms.
* ``/tf``: one ``foxglove.FrameTransforms`` per control step with one ``world -> body`` transform per body
  (translation ``xpos``, rotation ``xquat``). Body 0 *is* the ``world`` frame, the fixed root: it gets no
  transform and its geoms (the floor) are drawn in ``world``.
* one JSON channel per entry of ``step_channels`` (action, reward components, task metric, events), one
  message per step, each with a JSON schema inferred from the arrays.
* a metadata record ``"orso"`` with the caller's strings (task, arm, candidate code, config).

Every message's log time, and every transform's timestamp, is the simulation time in nanoseconds, so
Foxglove's playback runs at simulated speed. The foxglove SDK encodes its schemas as protobuf (schema
encoding ``protobuf``, a serialized ``FileDescriptorSet``; message encoding ``protobuf``); JSON channels
carry schema encoding ``jsonschema`` and message encoding ``json``. Chunks are zstd compressed.

Files are written to ``<name>.mcap.tmp``, fsynced and renamed, so a killed writer never leaves a half
file under the final name; a leftover ``.tmp`` is not an episode and is overwritten by the next try.

The timeline file (``write_timeline``) holds one JSON message per selection step on
``/selection`` at log time ``step`` seconds, so Foxglove's clock reads the selection step; the message
also carries ``env_steps`` for plots against experience. The whole file is rewritten from the run's
history at every step (5 ms at 100 records, 50 ms at 2000 on 2 cores: O(n) per step, negligible next to
a PPO iteration), which makes it kill-safe and resumable without any chunk surgery.

``foxglove_layout``/``write_layout`` build the Foxglove layout (``experiments/foxglove_layout.json``).
Reading the files back (tests, benchmarks): ``mcap_read.py``.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import foxglove
import mujoco
import numpy as np
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    KeyValuePair,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)

from orso_warp.run_dir import atomic_write

WORLD_FRAME = "world"
SCENE_TOPIC = "/scene"
TF_TOPIC = "/tf"
SELECTION_TOPIC = "/selection"
METADATA_NAME = "orso"
PLANE_EXTENT = 50.0
"""Half-size (m) drawn for an infinite MuJoCo plane (size 0)."""
PLANE_THICKNESS = 1e-3
_DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)
_NS = 1_000_000_000
# plain ints: pybind11 enums do not compare equal to numpy ints inside ``in`` tests
_PLANE, _SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER, _BOX, _MESH = (
    int(getattr(mujoco.mjtGeom, f"mjGEOM_{k}")) for k in ("PLANE", "SPHERE", "CAPSULE", "ELLIPSOID", "CYLINDER", "BOX", "MESH"))


# --------------------------------------------------------------------------------------------------- scene


def body_frame_ids(mjm: mujoco.MjModel) -> list[str]:
    """Foxglove frame id of every body: its name, ``body{i}`` when unnamed; body 0 is ``world``."""
    names = [WORLD_FRAME] + [mjm.body(i).name or f"body{i}" for i in range(1, mjm.nbody)]
    if len(set(names)) != len(names):
        raise ValueError(f"body frame ids are not unique: {names}")
    return names


def _geom_rgba(mjm: mujoco.MjModel, g: int) -> np.ndarray:
    rgba = mjm.geom_rgba[g]
    # MuJoCo draws a geom with a material in the material's colour unless the geom sets its own.
    if mjm.geom_matid[g] >= 0 and tuple(rgba) == _DEFAULT_RGBA:
        return mjm.mat_rgba[mjm.geom_matid[g]]
    return rgba


def _pose(pos: np.ndarray, quat: np.ndarray) -> Pose:
    """Pose from a position and a MuJoCo (w, x, y, z) quaternion."""
    return Pose(
        position=Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
        orientation=Quaternion(x=float(quat[1]), y=float(quat[2]), z=float(quat[3]), w=float(quat[0])),
    )


def _offset(pos: np.ndarray, quat: np.ndarray, local: Sequence[float]) -> np.ndarray:
    """pos + R(quat) @ local: a point given in the geom frame, expressed in the body frame."""
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(local, dtype=np.float64), quat)
    return pos + out


def _geom_primitives(mjm: mujoco.MjModel, g: int, color: Color) -> dict[str, list] | None:
    """SceneEntity primitive lists for geom ``g`` posed in its body frame, None for unsupported types."""
    gtype, size = int(mjm.geom_type[g]), mjm.geom_size[g]
    pos, quat = mjm.geom_pos[g].astype(np.float64), mjm.geom_quat[g].astype(np.float64)
    pose = _pose(pos, quat)
    if gtype == _PLANE:
        hx = size[0] if size[0] > 0 else PLANE_EXTENT
        hy = size[1] if size[1] > 0 else PLANE_EXTENT
        top_at_zero = _pose(_offset(pos, quat, (0.0, 0.0, -PLANE_THICKNESS / 2)), quat)
        return {"cubes": [CubePrimitive(pose=top_at_zero, size=Vector3(x=2 * hx, y=2 * hy, z=PLANE_THICKNESS),
                                        color=color)]}
    if gtype == _SPHERE:
        d = 2 * float(size[0])
        return {"spheres": [SpherePrimitive(pose=pose, size=Vector3(x=d, y=d, z=d), color=color)]}
    if gtype == _ELLIPSOID:
        sx, sy, sz = (2 * float(s) for s in size)
        return {"spheres": [SpherePrimitive(pose=pose, size=Vector3(x=sx, y=sy, z=sz), color=color)]}
    if gtype == _BOX:
        sx, sy, sz = (2 * float(s) for s in size)
        return {"cubes": [CubePrimitive(pose=pose, size=Vector3(x=sx, y=sy, z=sz), color=color)]}
    if gtype in (_CYLINDER, _CAPSULE):
        r, h = float(size[0]), float(size[1])
        # Foxglove's scales default to 0 (a cone to a point): a straight cylinder needs both at 1.
        cyl = CylinderPrimitive(pose=pose, size=Vector3(x=2 * r, y=2 * r, z=2 * h), bottom_scale=1.0,
                                top_scale=1.0, color=color)
        if gtype == _CYLINDER:
            return {"cylinders": [cyl]}
        caps = [SpherePrimitive(pose=_pose(_offset(pos, quat, (0.0, 0.0, s * h)), quat),
                                size=Vector3(x=2 * r, y=2 * r, z=2 * r), color=color) for s in (-1.0, 1.0)]
        return {"cylinders": [cyl], "spheres": caps}
    if gtype == _MESH:
        m = mjm.geom_dataid[g]
        va, vn = mjm.mesh_vertadr[m], mjm.mesh_vertnum[m]
        fa, fn = mjm.mesh_faceadr[m], mjm.mesh_facenum[m]
        points = [Point3(x=x, y=y, z=z) for x, y, z in mjm.mesh_vert[va:va + vn].tolist()]
        indices = mjm.mesh_face[fa:fa + fn].reshape(-1).tolist()
        return {"triangles": [TriangleListPrimitive(pose=pose, points=points, color=color, indices=indices)]}
    return None  # hfield, sdf: not drawn


def scene_update_from_model(mjm: mujoco.MjModel, timestamp_ns: int = 0) -> SceneUpdate:
    """One frame-locked SceneEntity (id ``geom{i}``) per visible geom, drawn in its body's frame."""
    frames = body_frame_ids(mjm)
    stamp = Timestamp(timestamp_ns // _NS, timestamp_ns % _NS)
    entities = []
    for g in range(mjm.ngeom):
        rgba = _geom_rgba(mjm, g)
        if mjm.geom_group[g] > 2 or rgba[3] <= 0:
            continue
        color = Color(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))
        prims = _geom_primitives(mjm, g, color)
        if prims is None:
            continue
        name = mjm.geom(g).name
        entities.append(SceneEntity(
            timestamp=stamp, frame_id=frames[mjm.geom_bodyid[g]], id=f"geom{g}", frame_locked=True,
            metadata=[KeyValuePair(key="geom", value=name)] if name else None, **prims,
        ))
    return SceneUpdate(entities=entities)


# ------------------------------------------------------------------------------------------------ writing


def _write_options() -> MCAPWriteOptions:
    # compression_threads=0: no zstd worker threads on machines shared by several trainers.
    return MCAPWriteOptions(compression=MCAPCompression.Zstd, compression_threads=0)


def _json_type(value: Any) -> dict[str, Any]:
    """A JSON schema for one JSON-able value (used for Foxglove's topic and field hints)."""
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, int):
        return {"type": "integer"}
    if isinstance(value, float) or value is None:
        return {"type": ["number", "null"]}
    if isinstance(value, str):
        return {"type": "string"}
    if isinstance(value, Mapping):
        return {"type": "object", "properties": {str(k): _json_type(v) for k, v in value.items()}}
    if isinstance(value, (list, tuple)):
        return {"type": "array", "items": _json_type(value[0]) if value else {}}
    raise TypeError(f"not JSON-able: {type(value).__name__}")


def _column(name: str, arr: np.ndarray, n: int) -> list[Any]:
    """(T, ...) array -> T JSON-able values; non-finite floats become null (JSON has no NaN)."""
    arr = np.asarray(arr)
    if arr.shape[:1] != (n,):
        raise ValueError(f"field {name!r}: leading dim {arr.shape[:1]} != number of steps {n}")
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        obj = arr.astype(object)
        obj[~np.isfinite(arr)] = None
        return obj.tolist()
    if arr.dtype.kind in "USO":
        return arr.astype(str).tolist() if arr.dtype.kind != "O" else arr.tolist()
    return arr.tolist()


def _json_channel(ctx: foxglove.Context, topic: str, schema: dict[str, Any]) -> foxglove.Channel:
    """A JSON channel whose jsonschema is named after the topic ("/reward" -> "orso.reward")."""
    name = "orso." + (topic.strip("/").replace("/", ".") or "root")
    return foxglove.Channel(topic, message_encoding="json", context=ctx, schema=foxglove.Schema(
        name=name, encoding="jsonschema", data=json.dumps(schema).encode()))


def _json_messages(step_channels: Mapping[str, Mapping[str, np.ndarray]],
                   n: int) -> list[tuple[str, dict[str, Any], list[bytes]]]:
    """(topic, jsonschema, n serialized messages) per topic; one message per step with every field."""
    out = []
    for topic, fields in step_channels.items():
        cols = {k: _column(k, v, n) for k, v in fields.items()}
        msgs = [dict(zip(cols, row, strict=True)) for row in zip(*cols.values(), strict=True)] if cols else []
        schema = _json_type(msgs[0]) if msgs else {"type": "object"}
        out.append((topic, schema, [json.dumps(m, allow_nan=False).encode() for m in msgs]))
    return out


def write_episode(path: Path, mjm: mujoco.MjModel, times: np.ndarray, xpos: np.ndarray, xquat: np.ndarray,
                  step_channels: Mapping[str, Mapping[str, np.ndarray]] | None = None,
                  metadata: Mapping[str, str] | None = None) -> Path:
    """Write one episode to ``path`` atomically and return it.

    times: (T,) simulation time (s) of each control step, non-decreasing.
    xpos: (T, nbody, 3) body positions in the world frame, as ``MjData.xpos``.
    xquat: (T, nbody, 4) body orientations (w, x, y, z), as ``MjData.xquat``. Row 0 (world) is ignored.
    step_channels: {topic: {field: (T,) or (T, k) array}}; each topic is a JSON channel, one message per
        step holding every field of that step, e.g. {"/reward": {"total": r, "progress": p}}.
    metadata: strings stored in the ``"orso"`` metadata record (task, arm, candidate code, config).
    """
    times = np.asarray(times, dtype=np.float64)
    n = times.shape[0]
    if times.ndim != 1 or xpos.shape != (n, mjm.nbody, 3) or xquat.shape != (n, mjm.nbody, 4):
        raise ValueError(f"expected times (T,), xpos (T, {mjm.nbody}, 3), xquat (T, {mjm.nbody}, 4); "
                         f"got {times.shape}, {xpos.shape}, {xquat.shape}")
    t_ns = np.round(times * _NS).astype(np.int64)
    if n and (np.diff(t_ns) < 0).any():
        raise ValueError("times must be non-decreasing")
    frames = body_frame_ids(mjm)[1:]
    scene = scene_update_from_model(mjm, int(t_ns[0]) if n else 0)
    json_msgs = _json_messages(step_channels or {}, n)  # bad input raises before any file exists

    def write(tmp: Path) -> None:
        ctx = foxglove.Context()  # a private context: no other sink sees these channels
        writer = foxglove.open_mcap(tmp, allow_overwrite=True, context=ctx, writer_options=_write_options())
        scene_ch = SceneUpdateChannel(SCENE_TOPIC, context=ctx)
        tf_ch = FrameTransformsChannel(TF_TOPIC, context=ctx)
        json_chs = [(_json_channel(ctx, topic, schema), msgs) for topic, schema, msgs in json_msgs]
        if metadata:
            writer.write_metadata(METADATA_NAME, dict(metadata))
        if n:
            scene_ch.log(scene, log_time=int(t_ns[0]))
        pos = xpos[:, 1:].tolist()  # one bulk conversion; per-element numpy access is far slower
        quat = xquat[:, 1:].tolist()
        for t, ns in enumerate(t_ns.tolist()):
            stamp = Timestamp(ns // _NS, ns % _NS)
            tf_ch.log(FrameTransforms(transforms=[
                FrameTransform(timestamp=stamp, parent_frame_id=WORLD_FRAME, child_frame_id=f,
                               translation=Vector3(x=p[0], y=p[1], z=p[2]),
                               rotation=Quaternion(x=q[1], y=q[2], z=q[3], w=q[0]))
                for f, p, q in zip(frames, pos[t], quat[t], strict=True)
            ]), log_time=ns)
            for ch, msgs in json_chs:
                ch.log(msgs[t], log_time=ns)
        writer.close()

    return atomic_write(path, write)


def write_timeline(path: Path, records: Sequence[Mapping[str, Any]],
                   metadata: Mapping[str, str] | None = None) -> Path:
    """Rewrite the timeline file atomically from the run's records (each with ``step`` and ``env_steps``).

    One JSON message per record on ``/selection`` at log time ``step`` seconds; steps must increase.
    """
    steps = [int(r["step"]) for r in records]
    if any(b <= a for a, b in itertools.pairwise(steps)):
        raise ValueError(f"timeline steps must strictly increase: {steps}")

    def write(tmp: Path) -> None:
        ctx = foxglove.Context()
        writer = foxglove.open_mcap(tmp, allow_overwrite=True, context=ctx, writer_options=_write_options())
        schema = _json_type(dict(records[0])) if records else {"type": "object"}
        channel = _json_channel(ctx, SELECTION_TOPIC, schema)
        if metadata:
            writer.write_metadata(METADATA_NAME, dict(metadata))
        for step, rec in zip(steps, records, strict=True):
            channel.log(json.dumps(rec, allow_nan=False).encode(), log_time=step * _NS)
        writer.close()

    return atomic_write(path, write)


# ------------------------------------------------------------------------------------------------- layout


def _plot(title: str, paths: Sequence[tuple[str, str]]) -> dict[str, Any]:
    return {
        "paths": [{"value": v, "label": label, "enabled": True, "timestampMethod": "receiveTime"}
                  for v, label in paths],
        "showLegend": True, "legendDisplay": "floating", "showXAxisLabels": True, "showYAxisLabels": True,
        "isSynced": True, "xAxisVal": "timestamp", "foxglovePanelTitle": title,
    }


def foxglove_layout(follow_frame: str = "torso", reward_components: Sequence[str] = ("total",),
                    n_arms: int = 4) -> dict[str, Any]:
    """A Foxglove layout (the app's "Export layout" JSON): 3D view following ``follow_frame``, and plots of
    ``/reward.<component>``, ``/task_metric.value`` and the timeline's ``/selection.estimates[k]`` and
    ``/selection.pulls[k]`` for k < n_arms. ``experiments/foxglove_layout.json`` is this with the defaults.
    """
    three_d = {
        "followTf": follow_frame, "followMode": "follow-position",
        "cameraState": {"distance": 4.0, "perspective": True, "phi": 60.0, "thetaOffset": 45.0,
                        "targetOffset": [0.0, 0.0, 0.0], "fovy": 45.0, "near": 0.01, "far": 1000.0},
        "scene": {"transforms": {"showLabel": False, "axisSize": 0.1}},
        "topics": {SCENE_TOPIC: {"visible": True}},
        "layers": {"grid": {"layerId": "foxglove.Grid", "visible": True, "frameId": WORLD_FRAME, "size": 20,
                            "divisions": 20, "lineWidth": 1, "color": "#248eff66", "position": [0, 0, 0],
                            "rotation": [0, 0, 0], "order": 1}},
        "foxglovePanelTitle": "Robot",
    }
    panels = {
        "3D!robot": three_d,
        "Plot!reward": _plot("Reward components", [(f"/reward.{c}", c) for c in reward_components]),
        "Plot!task_metric": _plot("Task metric", [("/task_metric.value", "task metric")]),
        "Plot!estimates": _plot("Selection: task-metric estimate per arm",
                                [(f"/selection.estimates[{k}]", f"arm {k}") for k in range(n_arms)]),
        "Plot!pulls": _plot("Selection: pulls per arm",
                            [(f"/selection.pulls[{k}]", f"arm {k}") for k in range(n_arms)]),
    }
    plots = {"direction": "column", "splitPercentage": 50,
             "first": {"direction": "column", "first": "Plot!reward", "second": "Plot!task_metric"},
             "second": {"direction": "column", "first": "Plot!estimates", "second": "Plot!pulls"}}
    return {
        "configById": panels, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1.0},
        "layout": {"direction": "row", "splitPercentage": 55, "first": "3D!robot", "second": plots},
    }


def write_layout(path: Path, **kwargs: Any) -> Path:
    """Write ``foxglove_layout(**kwargs)`` as indented JSON (e.g. next to a run, with its own components)."""
    path = Path(path)
    path.write_text(json.dumps(foxglove_layout(**kwargs), indent=2) + "\n")
    return path
