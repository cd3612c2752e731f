"""Take the winner home: an arm's actor as ONNX and TorchScript, and ``play``, which runs an exported file.

``orso-warp export RUN_DIR`` writes, for the run's best arm (or ``--arm ID``)::

    RUN_DIR/export/<arm>.onnx   obs (batch, num_obs) float32 -> actions (batch, num_actions) float32
    RUN_DIR/export/<arm>.pt     the same function as TorchScript (torch.jit.load)
    RUN_DIR/export/<arm>.json   what they are: task, observation and action layout, candidate (name, code,
                                sha256), the commit and versions that trained it

``<arm>`` names the arm as its recorded episodes do: ``arm<k>_<name>``, ``round<r>_arm<k>_<name>`` for an
arm of candidate set r > 0. Both files are rsl-rl's own export modules (``MLPModel.as_onnx`` /
``as_jit``): observation normaliser, MLP and deterministic output (the Gaussian's mean), so they take raw
observations and return the mean action; the env then clips it to [-1, 1] and scales it (``action.scale``).

``play`` rolls an exported file out in its task, one world per episode, seeded as ``record`` seeds its
env: ``play FILE --episodes N --seed 0`` plays the episodes ``record RUN_DIR --episodes N`` writes.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from orso_warp import checkpoint
from orso_warp.arms import PPOConfig
from orso_warp.env import EnvConfig, OrsoEnv
from orso_warp.provenance import provenance
from orso_warp.record import ArmChoice, resolve_arm
from orso_warp.run_dir import RunDir, atomic_write_json
from orso_warp.sim import load_mjcf, warp_device
from orso_warp.task import Task, get_task
from orso_warp.task_copy import run_config

FORMAT_VERSION = 1
ONNX_OPSET = 18  # what rsl-rl's OnPolicyRunner.export_policy_to_onnx uses
SUFFIX = {"onnx": ".onnx", "torchscript": ".pt"}
Policy = Callable[[TensorDict], torch.Tensor]
"""obs TensorDict (num_envs rows) -> actions (num_envs, num_actions) on the obs' device."""


def actor_from_checkpoint(ckpt: dict, ppo: PPOConfig, num_obs: int, num_actions: int) -> MLPModel:
    """The rsl-rl actor of an arm checkpoint (CPU, eval mode), built as ``PPO.construct_algorithm`` builds it."""
    rcfg = ppo.rsl_rl_cfg()
    obs = TensorDict({"policy": torch.zeros(1, num_obs)}, batch_size=[1])  # the env's one observation group
    kw = {k: v for k, v in rcfg["actor"].items() if k != "class_name"}
    actor = MLPModel(obs, rcfg["obs_groups"], "actor", num_actions, **kw)
    actor.load_state_dict(ckpt["actor_state_dict"], strict=True)
    return actor.eval()


def write_onnx(actor: MLPModel, path: Path) -> None:
    """rsl-rl's ONNX export of the actor with a dynamic batch dimension, in one file (no external data)."""
    model = actor.as_onnx().eval()
    torch.onnx.export(model, model.get_dummy_inputs(), str(path), export_params=True, opset_version=ONNX_OPSET,
                      input_names=model.input_names, output_names=model.output_names,
                      dynamic_shapes=({0: torch.export.Dim("batch")},), external_data=False, verbose=False)


def write_torchscript(actor: MLPModel, path: Path) -> None:
    """rsl-rl's TorchScript export of the actor (``OnPolicyRunner.export_policy_to_jit``)."""
    torch.jit.script(actor.as_jit().eval()).save(str(path))


def trained_provenance(rd: RunDir) -> tuple[dict, str]:
    """The run's own record of commit and versions (provenance.json, or a "provenance" entry of config.json or
    summary.json), else ``provenance()`` now; the second value says which."""
    for path, key in ((rd.path / "provenance.json", None), (rd.config, "provenance"), (rd.summary, "provenance")):
        if path.is_file():
            record = json.loads(path.read_text())
            record = record if key is None else record.get(key)
            if record:
                return record, f"run: {path.name}"
    return provenance(), "export time: the run recorded none (commit and versions of the exporting checkout)"


def _defined_in(fn: Callable) -> str:
    """``cartpole/task.py:observations``: where a task function is written."""
    try:
        src = Path(inspect.getsourcefile(fn) or "?")
    except TypeError:
        return getattr(fn, "__qualname__", "?")
    return f"{src.parent.name}/{src.name}:{fn.__name__}"


def export_metadata(task: Task, task_source: str, mjm, rd: RunDir, choice: ArmChoice, ckpt: dict, ppo: PPOConfig,
                    files: dict[str, str]) -> dict:
    """The JSON beside the exported files (``mjm``: the task's MuJoCo model)."""
    import mujoco

    scale = torch.as_tensor(task.action_scale, dtype=torch.float32).expand(mjm.nu)
    prov, prov_source = trained_provenance(rd)
    summary = rd.read_json(rd.summary) if rd.summary.is_file() else {}
    groups = ppo.rsl_rl_cfg()["obs_groups"]["actor"]
    return {
        "format_version": FORMAT_VERSION,
        "files": files,
        "task": {"name": task.name, "source": task_source, "description": task.description,
                 "metric": task.metric_doc, "metric_reduction": task.metric_reduction,
                 "episode_length": task.episode_length, "control_dt": float(mjm.opt.timestep * task.frame_skip)},
        "observation": {"input": "obs", "shape": ["batch", task.num_obs], "dtype": "float32", "size": task.num_obs,
                        "groups": groups, "layout": {"policy": [0, task.num_obs]},
                        "function": _defined_in(task.observations), "normalised_inside": ppo.obs_normalization},
        "action": {"output": "actions", "shape": ["batch", mjm.nu], "dtype": "float32", "size": mjm.nu,
                   "scale": scale.tolist(), "clip": [-1.0, 1.0], "ctrl": "ctrl = clip(actions, -1, 1) * scale",
                   "actuators": [mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"actuator{i}"
                                 for i in range(mjm.nu)]},
        "policy": {"arm": choice.arm, "round": choice.round, "iterations": ckpt.get("iter"),
                   "checkpoint": str(choice.checkpoint.relative_to(rd.path)), "output": "mean action (deterministic)",
                   "hidden_dims": list(ppo.hidden_dims), "activation": ppo.activation,
                   "is_best": summary.get("best_arm") == choice.arm and summary.get("best_round", 0) == choice.round,
                   "task_score": summary.get("task_score")},
        "candidate": {"name": choice.name, "code_sha256": hashlib.sha256(choice.code.encode()).hexdigest(),
                      "code": choice.code},
        "provenance": prov,
        "provenance_source": prov_source,
    } | ({"exported_with": provenance()} if prov_source.startswith("run") else {})


def export_run(run_dir: str | Path, arm: str | int = "best", fmt: Literal["onnx", "torchscript", "both"] = "both",
               round_index: int | None = None) -> dict[str, Path]:
    """``orso-warp export``: write an arm's actor to RUN_DIR/export/; returns {"onnx"/"torchscript"/"json": path}."""
    if fmt not in ("onnx", "torchscript", "both"):
        raise ValueError(f"format must be onnx, torchscript or both, got {fmt!r}")
    rd = RunDir(run_dir)
    choice = resolve_arm(rd, arm, round_index)
    cfg = run_config(rd.path, rd.read_config())  # "task": the run's copy of a task file
    task = get_task(cfg["task"])
    ppo_dict = cfg.get("ppo", {})
    ppo = PPOConfig(**{**ppo_dict, "hidden_dims": tuple(ppo_dict.get("hidden_dims", PPOConfig().hidden_dims))})
    ckpt = checkpoint.load(choice.checkpoint, map_location="cpu", weights_only=True)  # tensors, numbers, names
    mjm = load_mjcf(task.mjcf, task.physics)
    actor = actor_from_checkpoint(ckpt, ppo, task.num_obs, mjm.nu)
    out = rd.path / "export"
    out.mkdir(exist_ok=True)
    formats = ("onnx", "torchscript") if fmt == "both" else (fmt,)
    paths = {f: out / f"{choice.tag}{SUFFIX[f]}" for f in formats}
    if "onnx" in paths:
        write_onnx(actor, paths["onnx"])
    if "torchscript" in paths:
        write_torchscript(actor, paths["torchscript"])
    meta = export_metadata(task, cfg["task"], mjm, rd, choice, ckpt, ppo, {f: p.name for f, p in paths.items()})
    paths["json"] = out / f"{choice.tag}.json"
    atomic_write_json(paths["json"], meta)
    return paths


# -- play ---------------------------------------------------------------------------------------------


def load_exported(path: str | Path, device: str | torch.device) -> tuple[Policy, dict]:
    """An exported .pt or .onnx file as a policy on ``device``, and the JSON written beside it."""
    path = Path(path)
    meta_path = path.with_suffix(".json")
    if path.suffix not in (".pt", ".onnx"):
        raise ValueError(f"{path}: expected an exported .pt (TorchScript) or .onnx file, or a run folder")
    if not path.is_file():
        raise FileNotFoundError(f"no exported policy at {path}")
    if not meta_path.is_file():
        raise FileNotFoundError(f"{meta_path} missing: play reads the task from the JSON `orso-warp export` writes")
    meta = json.loads(meta_path.read_text())
    groups = meta["observation"]["groups"]
    device = torch.device(device)

    def inputs(obs: TensorDict) -> torch.Tensor:
        return torch.cat([obs[g] for g in groups], dim=-1)

    if path.suffix == ".pt":
        module = torch.jit.load(str(path), map_location=device).eval()
        return (lambda obs: module(inputs(obs))), meta
    try:
        import onnxruntime as ort
    except ImportError:
        raise ValueError(f"playing {path.name} needs onnxruntime (pip install onnxruntime); "
                         f"the TorchScript file {path.with_suffix('.pt').name} needs only torch") from None
    providers = ["CPUExecutionProvider"]
    if device.type == "cuda" and "CUDAExecutionProvider" in ort.get_available_providers():
        providers.insert(0, "CUDAExecutionProvider")
    session = ort.InferenceSession(str(path), providers=providers)
    name_in, name_out = meta["observation"]["input"], meta["action"]["output"]

    def policy(obs: TensorDict) -> torch.Tensor:  # onnxruntime reads host memory: one copy each way
        (a,) = session.run([name_out], {name_in: inputs(obs).cpu().numpy()})
        return torch.from_numpy(a).to(device)

    return policy, meta


def policy_file(source: str | Path) -> Path:
    """The file ``play`` runs: ``source`` itself, or a run folder's best arm export (.pt, else .onnx),
    exported as TorchScript first when the folder has none."""
    source = Path(source)
    if not source.is_dir():
        return source
    rd = RunDir(source)
    choice = resolve_arm(rd, "best")
    for suffix in (".pt", ".onnx"):
        path = rd.path / "export" / f"{choice.tag}{suffix}"
        if path.is_file() and path.with_suffix(".json").is_file():
            return path
    print(f"[play] {rd.path / 'export'} has no export of the best arm: exporting it (TorchScript)", file=sys.stderr)
    return export_run(rd.path, "best", "torchscript")["torchscript"]


def rollout_metrics(task: Task, policy: Policy, episodes: int, device: str | None = None,
                    seed: int = 0) -> tuple[list[float], list[int]]:
    """Task metric and length of one episode per world, deterministic actions. The env is built and reset
    as ``record.rollout_and_write`` builds and resets it, so the same seed gives the same episodes."""
    env = OrsoEnv(task, EnvConfig(num_envs=episodes, device=device, seed=seed, use_cuda_graph=False,
                                  warn_without_reward=False))  # the task metric only
    dev = env.device
    metric = torch.full((episodes,), float("nan"), device=dev)
    """(episodes,) task metric of each world's first episode (NaN: diverged, see OrsoEnv)."""
    length = torch.zeros(episodes, dtype=torch.long, device=dev)
    alive = torch.ones(episodes, dtype=torch.bool, device=dev)
    obs = env.reset_all()
    with torch.inference_mode():
        for t in range(task.episode_length):
            obs, _, dones, extras = env.step(policy(obs))
            ended = dones & alive
            metric = torch.where(ended, extras["episode_metric"], metric)
            length = torch.where(ended, t + 1, length)
            alive &= ~dones
            if t % 50 == 49 and not bool(alive.any()):  # one host check every 50 steps
                break
    return metric.cpu().tolist(), length.cpu().tolist()


def play(source: str | Path, episodes: int = 1, device: str | None = None, seed: int = 0,
         record: bool = False) -> dict:
    """``orso-warp play``: roll the exported policy out; with ``record`` also write its episodes as MCAP.

    Returns {"file", "task", "metrics" (per episode), "lengths", "episodes_mcap" (paths, with record)}.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    device = warp_device(device)  # as the env resolves it: the policy runs where the env's tensors are
    path = policy_file(source)
    policy, meta = load_exported(path, device)
    task = get_task(meta["task"]["source"])
    metrics, lengths = rollout_metrics(task, policy, episodes, device, seed)
    result = {"file": path, "task": task.name, "metric": task.metric_doc, "metrics": metrics, "lengths": lengths}
    if record:
        from orso_warp.candidates import candidate_from_code
        from orso_warp.record import rollout_and_write

        cand = meta["candidate"]
        run = path.parent.parent
        out = RunDir(run).episodes if RunDir(run).exists() else path.parent / "episodes"
        info = {"task": task.name, "arm": str(meta["policy"]["arm"]), "round": str(meta["policy"]["round"]),
                "candidate": cand["name"], "reward_code": cand["code"], "policy_file": path.name, "seed": str(seed),
                "export": json.dumps({k: v for k, v in meta.items() if k != "candidate"})}
        result["episodes_mcap"] = rollout_and_write(task, policy, candidate_from_code(cand["code"], cand["name"]),
                                                    episodes, out, f"play_{path.stem}", info, device=device, seed=seed)
    return result


__all__ = ["ArmChoice", "actor_from_checkpoint", "export_run", "load_exported", "play", "resolve_arm",
           "rollout_metrics"]
