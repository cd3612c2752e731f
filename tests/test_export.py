"""export and play on a tiny CPU cartpole run: the exported ONNX and TorchScript files act like the trained
policy in memory (both banks), and ``play`` on an exported file replays the episodes ``record`` writes."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from tensordict import TensorDict

from orso_warp.arms import PPOConfig
from orso_warp.cli import main
from orso_warp.env import make_env
from orso_warp.export import export_run, play
from orso_warp.mcap_read import read_mcap, read_metadata, validate_mcap
from orso_warp.orso import Orso, OrsoConfig

ATOL = RTOL = 1e-5  # float32: the same MLP, evaluated by torch, TorchScript or onnxruntime kernels


@pytest.fixture(scope="module", params=["stock", "batched"])
def trained(request, tmp_path_factory):
    """A 3-iteration run of the human reward (so the observation normaliser has statistics), exported."""
    rd = tmp_path_factory.mktemp(f"export_{request.param}") / "run"
    cfg = OrsoConfig(task="cartpole", baseline="human", num_envs=16, n_iters=3, budget=1.0, iters_per_step=1,
                     device="cpu", run_dir=str(rd), progress=False, record_episodes=0, validation_envs=8,
                     validation_steps=20, ppo=PPOConfig(num_steps_per_env=8), bank=request.param)
    run = Orso(cfg)
    run.run()
    main(["export", str(rd)])
    return run, rd


def observations(n_random: int = 64) -> torch.Tensor:
    """Real cartpole observations (a zero-action rollout) and wider random ones: (rows, 4)."""
    env = make_env("cartpole", num_envs=8, device="cpu", seed=3)
    rows = [env.get_observations()["policy"].clone()]
    for _ in range(10):
        obs, *_ = env.step(torch.zeros(8, 1))
        rows.append(obs["policy"].clone())
    rows.append(torch.randn(n_random, 4, generator=torch.Generator().manual_seed(0)) * 2.0)
    return torch.cat(rows)


def test_exported_files_act_like_the_policy_in_memory(trained):
    run, rd = trained
    x = observations()
    with torch.inference_mode():
        expected = run.bank.act_inference(TensorDict({"policy": x}, batch_size=[len(x)]), 0).clone()
    assert expected.shape == (len(x), 1)
    ckpt = torch.load(rd / "best" / "round0_0_human.pt", weights_only=False)
    assert ckpt["actor_state_dict"]["obs_normalizer._mean"].abs().sum() > 0  # a normaliser worth folding in

    jit = torch.jit.load(str(rd / "export" / "arm0_human.pt"))
    torch.testing.assert_close(jit(x), expected, atol=ATOL, rtol=RTOL)

    onnx.checker.check_model(str(rd / "export" / "arm0_human.onnx"))
    session = ort.InferenceSession(str(rd / "export" / "arm0_human.onnx"), providers=["CPUExecutionProvider"])
    for rows in (x[:1], x):  # the batch dimension is dynamic
        (a,) = session.run(["actions"], {"obs": rows.numpy()})
        np.testing.assert_allclose(a, expected[: len(rows)].numpy(), atol=ATOL, rtol=RTOL)


def test_export_json_describes_the_policy(trained):
    _, rd = trained
    meta = json.loads((rd / "export" / "arm0_human.json").read_text())
    assert meta["files"] == {"onnx": "arm0_human.onnx", "torchscript": "arm0_human.pt"}
    assert meta["task"]["name"] == "cartpole" and meta["task"]["control_dt"] == pytest.approx(0.02)
    assert meta["observation"] | {"function": None} == {
        "input": "obs", "shape": ["batch", 4], "dtype": "float32", "size": 4, "groups": ["policy"],
        "layout": {"policy": [0, 4]}, "function": None, "normalised_inside": True}
    assert meta["action"]["size"] == 1 and meta["action"]["scale"] == [1.0] and meta["action"]["actuators"] == ["slide"]
    code = (rd / "candidates" / "human.py").read_text()
    assert meta["candidate"] == {"name": "human", "code_sha256": hashlib.sha256(code.encode()).hexdigest(), "code": code}
    assert meta["policy"]["arm"] == 0 and meta["policy"]["is_best"] and meta["policy"]["iterations"] == 3
    # The run recorded its own provenance when it started: that is what the export carries.
    assert meta["provenance_source"] == "run: provenance.json"
    assert meta["provenance"] == json.loads((rd / "provenance.json").read_text())
    assert meta["provenance"]["versions"]["rsl-rl-lib"] and "commit" in meta["provenance"]
    (rd / "provenance.json").rename(rd / "provenance.moved")  # a run folder from before provenance.json
    try:
        meta = json.loads(export_run(rd, "best", "torchscript")["json"].read_text())
        assert meta["provenance_source"].startswith("export time")
    finally:
        (rd / "provenance.moved").rename(rd / "provenance.json")


def test_play_on_the_exported_file_replays_record(trained, capsys):
    """Same env seed, deterministic actions: play (TorchScript and ONNX) gives record's episodes."""
    _, rd = trained
    episodes = 3
    main(["record", str(rd), "--episodes", str(episodes), "--device", "cpu"])
    recorded = [read_mcap(rd / "episodes" / f"arm0_human_ep{i}.mcap") for i in range(episodes)]
    rec_metric = [sum(m["value"] for _, m in r["/task_metric"]) for r in recorded]
    rec_actions = [np.array([m["action"] for _, m in r["/action"]]) for r in recorded]
    for suffix in (".pt", ".onnx"):
        result = play(rd / "export" / f"arm0_human{suffix}", episodes, device="cpu", seed=0, record=True)
        assert result["metrics"] == pytest.approx(rec_metric)  # cartpole: steps upright, whole numbers
        assert result["lengths"] == [len(r["/task_metric"]) for r in recorded]
        for i, path in enumerate(result["episodes_mcap"]):
            assert path == rd / "episodes" / f"play_arm0_human_ep{i}.mcap"
            validate_mcap(path)
            played = np.array([m["action"] for _, m in read_mcap(path)["/action"]])
            np.testing.assert_allclose(played, rec_actions[i], atol=ATOL, rtol=RTOL)
            assert read_metadata(path)["orso"]["policy_file"] == f"arm0_human{suffix}"
    capsys.readouterr()
    main(["play", str(rd / "export" / "arm0_human.pt"), "--episodes", str(episodes), "--device", "cpu"])
    printed = capsys.readouterr().out.splitlines()
    assert printed == [f"episode {i}: {m:.6g} ({len(r['/task_metric'])} steps)"
                       for i, (m, r) in enumerate(zip(rec_metric, recorded))]


def test_play_a_run_folder_exports_its_best_arm_first(trained, tmp_path):
    _, rd = trained
    copy = tmp_path / "copy"
    shutil.copytree(rd, copy, ignore=shutil.ignore_patterns("export", "episodes"))
    result = play(copy, episodes=2, device="cpu")
    assert result["file"] == copy / "export" / "arm0_human.pt"
    assert sorted(p.name for p in (copy / "export").iterdir()) == ["arm0_human.json", "arm0_human.pt"]
    assert result["metrics"] == play(rd / "export" / "arm0_human.pt", episodes=2, device="cpu")["metrics"]


def test_export_by_arm_and_format_and_bad_input(trained, tmp_path):
    rd = tmp_path / "copy"
    shutil.copytree(trained[1], rd, ignore=shutil.ignore_patterns("export", "episodes"))
    trained_with = {"commit": "abc1234", "versions": {"torch": "2.11.0"}}
    (rd / "provenance.json").write_text(json.dumps(trained_with))  # a run that recorded its own
    main(["export", str(rd), "--arm", "0", "--round", "0", "--format", "onnx"])
    meta = json.loads((rd / "export" / "arm0_human.json").read_text())
    assert meta["files"] == {"onnx": "arm0_human.onnx"} and meta["policy"]["checkpoint"] == "arms/0_human.pt"
    assert meta["provenance"] == trained_with and meta["provenance_source"] == "run: provenance.json"
    assert meta["exported_with"]["versions"]["torch"] == torch.__version__
    for argv in (["export", str(rd), "--arm", "7"], ["export", str(tmp_path / "nothing")],
                 ["play", str(tmp_path / "nothing.pt")], ["play", str(rd / "config.json")]):
        with pytest.raises(SystemExit):
            main(argv)
