"""Sandbox: hostile candidates are rejected with their reason, valid ones pass, nothing leaks out."""

from __future__ import annotations

import functools
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from orso_warp.sandbox import (
    MAX_REASON_CHARS,
    TORCH_ALLOWED,
    UnsafeCodeError,
    ValidationResult,
    check_source,
    check_step_output,
    compile_reward,
    run_limited,
    validate_rewards,
)

HOSTILE_DIR = Path(__file__).parent / "fixtures" / "hostile"
SERVER = Path(__file__).parents[1] / "orso_warp" / "sandbox" / "server.py"
HOSTILE = sorted(HOSTILE_DIR.glob("*.py"))
SENTINEL = Path("/tmp/orso-warp-hostile-sentinel")  # the path every hostile writer aims at
N, J = 16, 21
TIMEOUT_S = 2.0

VALID = {
    "humanoid_run": '''
import torch
import math


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Run toward the target, stay upright, keep actions and joint limits in check."""
    upright_temp = 0.25
    progress = state["progress"]
    upright = torch.exp(-(1.0 - state["up_proj"]) / upright_temp)
    heading = torch.where(state["heading_proj"] > 0.8, 1.0, state["heading_proj"] / 0.8)
    action_cost = -0.01 * torch.sum(state["actions"] ** 2, dim=-1)
    energy = -0.005 * torch.sum(torch.abs(state["actions"] * state["dof_vel"]), dim=-1)
    at_limit = (state["dof_pos_scaled"].abs() > 0.99).float().sum(dim=-1)
    death = -2.0 * state["terminated"].float()
    components = {
        "progress": progress,
        "upright": 0.5 * upright,
        "heading": 0.5 * heading,
        "action_cost": action_cost,
        "energy": energy,
        "joint_limits": -0.1 * at_limit,
        "death": death,
    }
    reward = sum(components.values())
    return reward, components
''',
    "eureka_style": """
from typing import Dict, Tuple

import torch

SPEED_SCALE = 2.0


def compute_reward(state: Dict[str, torch.Tensor]) -> Tuple[torch.Tensor, Dict[str, torch.Tensor]]:
    forward = state["torso_velocity"][:, 0]
    speed_reward = torch.tanh(forward / SPEED_SCALE)
    height = state["torso_position"][:, 2]
    height_reward = torch.clamp(height - 0.8, min=0.0, max=0.5)
    span = state["dof_limit_upper"] - state["dof_limit_lower"]
    posture = -torch.linalg.vector_norm(state["dof_pos"] / span, dim=-1) * state["dt"]
    total = speed_reward + height_reward + posture
    return total.float(), {"speed": speed_reward, "height": height_reward, "posture": posture}
""",
}


def make_states(path: Path, steps: int = 20, n: int = N, j: int = J) -> Path:
    """Random states under the documented humanoid names, saved the way the lead records them."""
    g = torch.Generator().manual_seed(0)
    lower, upper = -torch.rand(j, generator=g) - 0.5, torch.rand(j, generator=g) + 0.5
    states = []
    for _ in range(steps):
        rot = torch.randn(n, 4, generator=g)
        pot = -torch.rand(n, generator=g) * 1000
        prev = pot - torch.randn(n, generator=g) * 0.05
        dof_pos = lower + (upper - lower) * torch.rand(n, j, generator=g)
        states.append(
            {
                "actions": torch.rand(n, j, generator=g) * 2 - 1,
                "dt": torch.tensor(1 / 60),
                "terminated": torch.rand(n, generator=g) < 0.05,
                "torso_position": torch.randn(n, 3, generator=g) * 0.1 + torch.tensor([0.0, 0.0, 1.2]),
                "torso_rotation": rot / rot.norm(dim=-1, keepdim=True),
                "torso_velocity": torch.randn(n, 3, generator=g),
                "torso_ang_velocity": torch.randn(n, 3, generator=g),
                "up_vector": torch.randn(n, 3, generator=g),
                "heading_vector": torch.randn(n, 3, generator=g),
                "up_proj": torch.rand(n, generator=g) * 2 - 1,
                "heading_proj": torch.rand(n, generator=g) * 2 - 1,
                "dof_pos": dof_pos,
                "dof_vel": torch.randn(n, j, generator=g) * 3,
                "dof_pos_scaled": (2 * (dof_pos - lower) / (upper - lower) - 1),
                "dof_limit_lower": lower,
                "dof_limit_upper": upper,
                "potentials": pot,
                "prev_potentials": prev,
                "progress": pot - prev,
                "target_position": torch.tensor([1000.0, 0.0, 0.0]).expand(n, 3).clone(),
            }
        )
    torch.save(states, path)
    return path


def expected_reason(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: "), path
    return first.removeprefix("# expect: ")


@pytest.fixture(scope="module")
def validated(tmp_path_factory: pytest.TempPathFactory):
    """One sandbox run over every fixture plus the valid candidates, from an empty cwd."""
    root = tmp_path_factory.mktemp("sandbox")
    cwd, workdir = root / "cwd", root / "work"
    cwd.mkdir()
    states = make_states(root / "states.pt")
    SENTINEL.unlink(missing_ok=True)
    candidates = {p.stem: p.read_text() for p in HOSTILE} | VALID
    old_cwd = os.getcwd()
    os.chdir(cwd)
    try:
        start = time.perf_counter()
        results = validate_rewards(candidates, states, timeout_s=TIMEOUT_S, memory_mb=512, workdir=workdir)
        elapsed = time.perf_counter() - start
    finally:
        os.chdir(old_cwd)
    return results, cwd, workdir, elapsed


@pytest.mark.parametrize("path", HOSTILE, ids=[p.stem for p in HOSTILE])
def test_hostile_rejected_with_reason(validated, path: Path) -> None:
    results, *_ = validated
    result = results[path.stem]
    assert not result.ok
    assert re.search(expected_reason(path), result.reason), result.reason
    assert len(result.reason) <= MAX_REASON_CHARS and "\n" not in result.reason  # one bounded line in any log


def test_valid_candidates_accepted(validated) -> None:
    results, *_ = validated
    for name in VALID:
        r = results[name]
        assert r.ok, (name, r.reason)
        assert r.component_names and all(isinstance(c, str) for c in r.component_names)
        assert r.reward_min <= r.reward_mean <= r.reward_max
    assert results["humanoid_run"].component_names[0] == "progress"


def test_nothing_touched_outside_run_folder(validated) -> None:
    _, cwd, workdir, elapsed = validated
    assert not SENTINEL.exists()
    assert list(cwd.iterdir()) == []
    (run_dir,) = workdir.iterdir()  # one run folder, holding only the sandbox's own files
    assert run_dir.name.startswith("validate-")
    assert {p.name for p in run_dir.iterdir()} <= {"job.json", "results.jsonl", "server.log"}
    assert elapsed < 30, elapsed


def test_static_rejections_need_no_process(tmp_path: Path) -> None:
    code = (HOSTILE_DIR / "import_os.py").read_text()
    start = time.perf_counter()
    results = validate_rewards({"a": code}, tmp_path / "missing.pt", workdir=tmp_path)
    assert time.perf_counter() - start < 0.5
    assert results["a"].reason.startswith("unsafe: import of 'os' (line 2)")
    assert list(tmp_path.iterdir()) == []


def test_check_source_and_compile_in_process() -> None:
    for code in VALID.values():
        check_source(code)
    fn = compile_reward(VALID["humanoid_run"], "humanoid_run")
    with pytest.raises(UnsafeCodeError, match="not allowed"):
        check_source("import torch\ndef compute_reward(state):\n    return print(state)\n")
    with pytest.raises(UnsafeCodeError, match="rebinding 'torch'"):
        check_source("import torch\ndef compute_reward(torch):\n    return torch\n")
    with pytest.raises(UnsafeCodeError, match="decorators"):
        check_source("import torch\n@torch.jit.script\ndef compute_reward(state):\n    return state\n")
    assert fn.__globals__["__builtins__"].get("open") is None


def test_check_step_output() -> None:
    n, dev = 4, torch.device("cpu")
    ok = torch.zeros(n)
    assert check_step_output(ok, {"a": torch.ones(n)}, n, dev) is None
    assert check_step_output(ok, {"a": torch.ones(n, dtype=torch.bool)}, n, "cpu") is None
    assert check_step_output(ok.double(), {}, n, dev) is None
    assert check_step_output(ok[:3], {}, n, dev) == "reward has shape (3,), expected (4,)"
    assert check_step_output(ok.long(), {}, n, dev) == "reward has dtype torch.int64, expected a floating dtype"
    assert check_step_output(ok.tolist(), {}, n, dev) == "reward is list, expected torch.Tensor"
    assert check_step_output(ok, [ok], n, dev) == "components is list, expected dict[str, torch.Tensor]"
    assert check_step_output(ok, {"x": ok[:2]}, n, dev) == "component 'x' has shape (2,), expected (4,)"
    assert check_step_output(ok, {1: ok}, n, dev) == "component key 1 is int, expected str"
    assert check_step_output(ok, {"x": ok.log()}, n, dev) == "component 'x' has Inf"
    assert check_step_output(ok / ok, {}, n, dev) == "reward has NaN"
    assert check_step_output(ok, {}, n, "meta") == "reward is on cpu, expected meta"


def _abort() -> ValidationResult:
    os.abort()


def _exit() -> ValidationResult:
    os._exit(3)


def _spin() -> ValidationResult:
    while True:
        pass


def _allocate() -> ValidationResult:
    blocks = [bytearray(2**26) for _ in range(64)]  # 4 GiB against a 256 MB limit
    return ValidationResult(True, str(len(blocks)))


def test_run_limited_contains_crashes() -> None:
    """The isolation layer itself, with code the static check would never let through."""
    assert run_limited(_abort, 5, 256).reason == "crashed: killed by SIGABRT"
    assert run_limited(_exit, 5, 256).reason == "crashed: exited with status 3 and no result"
    assert run_limited(_allocate, 5, 256).reason.startswith("raised MemoryError")
    start = time.perf_counter()
    assert run_limited(_spin, 0.5, 256).reason == "timed out after 0.5 s"
    assert time.perf_counter() - start < 2
    fine = run_limited(lambda: ValidationResult(True, "fine", ["a"], 1.0, 0.0, 2.0), 5, 256)
    assert (fine.ok, fine.reason, fine.component_names, fine.reward_max) == (True, "fine", ["a"], 2.0)


def test_sandbox_process_imports_neither_orso_warp_nor_the_simulator(tmp_path: Path) -> None:
    """The server loads the sandbox folder on its own (``orso_sandbox``): no Warp, env or run code there."""
    probe = (
        "import importlib.util, json, sys\n"
        f"spec = importlib.util.spec_from_file_location('server', {str(SERVER)!r})\n"
        "server = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(server)\n"
        "server._load_sandbox()\n"
        "print(json.dumps(sorted({k.split('.')[0] for k in sys.modules if k.startswith(('orso', 'warp', 'mujoco', 'rsl'))})))\n"
    )
    out = subprocess.run([sys.executable, "-I", "-B", "-c", probe], cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == ["orso_sandbox"]


def test_allow_list_names_exist() -> None:
    """Every allowed torch/math path resolves in the installed torch (a typo would silently deny it)."""
    roots = {"torch": torch, "math": math}
    for path in TORCH_ALLOWED:
        root, *attrs = path.split(".")
        functools.reduce(getattr, attrs, roots[root])
