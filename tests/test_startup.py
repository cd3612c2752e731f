"""Start-up: the CLI parses flags without the training stack, and a CPU-only machine starts quietly."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_cli_imports_no_training_stack():
    """`orso-warp --help` and a bad flag answer without importing torch, MuJoCo Warp or rsl-rl (docs/benchmarks.md)."""
    out = _python("import sys, orso_warp.cli, orso_warp.config\n"
                  "print(sorted(m for m in ('torch', 'mujoco_warp', 'rsl_rl', 'tensordict') if m in sys.modules))")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_task_api_needs_no_mujoco_warp():
    """A task file (and `orso-warp tasks`) needs the task API only, not the simulator."""
    out = _python("import sys\nfrom orso_warp.task import get_task\nget_task('cartpole')\n"
                  "print('mujoco_warp' in sys.modules)")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_no_cuda_driver_warning_on_a_cpu_only_machine():
    out = _python("import orso_warp, warp\nprint(warp.get_cuda_device_count())")
    assert out.returncode == 0, out.stderr
    assert "CUDA warning" not in out.stderr
    if out.stdout.strip() == "0":  # no GPU: the warning Warp would print is gone, and nothing else is said
        assert "Could not find or load" not in out.stderr


def test_training_stack_loaded_after_the_sandbox_is_not_tampering():
    """With lazy imports the sandbox's baseline can come before rsl-rl, whose torch._dynamo rebinds torch.manual_seed."""
    out = _python("from orso_warp import sandbox\nimport rsl_rl.algorithms, tensordict\n"
                  "print(sandbox.integrity.check_and_restore())")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "([], [])"
