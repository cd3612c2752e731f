"""Packaging: the wheel carries the shipped tasks and reward candidates, and an installed copy finds them."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _have(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """Build a wheel from a clean copy of the sources (no egg-info, build/ or caches of the checkout)."""
    tmp = tmp_path_factory.mktemp("pkg")
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        if (ROOT / name).exists():
            shutil.copy2(ROOT / name, src / name)
    for name in ("orso_warp", "envs", "rewards"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    dist = tmp / "dist"
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(src)]
    if _have("setuptools") and _have("wheel"):
        cmd.insert(4, "--no-build-isolation")  # offline; otherwise pip fetches the build backend
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    (whl,) = dist.glob("orso_warp-*.whl")
    return whl


def test_wheel_contains_tasks_and_candidates(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {
        "orso_warp/task.py",
        "orso_warp/sandbox/__init__.py",
        "orso_warp/sandbox/server.py",
        "orso_warp/selectors/__init__.py",
        "orso_warp/selectors/balancing.py",
        "orso_warp/generate/llm.py",
        "orso_warp/envs/__init__.py",
        "orso_warp/rewards/__init__.py",
    }
    expected.add("orso_warp/envs/shadow_hand/LICENSE.md")  # a copied model's license travels with it
    for task in ("cartpole", "ant", "humanoid", "ballbalance", "allegro_hand", "shadow_hand", "franka_cabinet"):
        expected |= {f"orso_warp/envs/{task}/task.py", f"orso_warp/envs/{task}/{task}.xml",
                     f"orso_warp/rewards/{task}/human.py"}
        for f in (ROOT / "rewards" / task).glob("*.py"):
            expected.add(f"orso_warp/rewards/{task}/{f.name}")
    assert expected <= names, sorted(expected - names)
    assert not any(n.startswith(("tests/", "experiments/", "runs/")) for n in names)
    entry_points = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    assert "orso-warp = orso_warp.cli:main" in zipfile.ZipFile(wheel).read(entry_points).decode()


def test_installed_copy_finds_its_shipped_files(wheel, tmp_path):
    site = tmp_path / "site"
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    probe = (
        "import json, torch\n"
        "import orso_warp\n"
        "from orso_warp.task import shipped_path, shipped_task_names, get_task\n"
        "from orso_warp.candidates import load_candidate_file\n"
        "t = get_task('cartpole')\n"
        "env = orso_warp.make_env('cartpole', num_envs=2, device='cpu')\n"
        "obs, rew, dones, extras = env.step(torch.zeros(2, 1))\n"
        "print(json.dumps({'package': orso_warp.__file__,\n"
        "    'xml': str(shipped_path('envs', 'humanoid', 'humanoid.xml')),\n"
        "    'xml_exists': shipped_path('envs', 'humanoid', 'humanoid.xml').is_file(),\n"
        "    'tasks': shipped_task_names(), 'cartpole_mjcf': str(t.mjcf),\n"
        "    'human': load_candidate_file(get_task('humanoid').human_reward).name,\n"
        "    'obs': list(obs['policy'].shape)}))\n"
    )
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin", "HOME": str(Path.home())}
    if "WARP_CACHE_PATH" in os.environ:
        env["WARP_CACHE_PATH"] = os.environ["WARP_CACHE_PATH"]
    res = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert Path(out["package"]).resolve().is_relative_to(site.resolve()), out  # not the checkout
    assert Path(out["xml"]).resolve().is_relative_to(site.resolve()) and out["xml_exists"], out
    assert Path(out["cartpole_mjcf"]).resolve().is_relative_to(site.resolve()), out
    assert out["tasks"] == ["allegro_hand", "ant", "ballbalance", "cartpole", "franka_cabinet", "humanoid", "shadow_hand"]
    assert out["human"] == "human" and out["obs"] == [2, 4]
