"""Where a result came from: commit, package versions, device and date, written beside every figure.

Also reads the lock (``requirements/lock.txt``, pip-compile output): the tests check the installed
set against it and ``experiments/device_bundle.sh`` packs its versions for the GPU host. This file
imports nothing heavy at the top, so it also runs as a script with a bare ``python3``::

    python3 -P orso_warp/provenance.py pins mujoco warp-lang rsl-rl-lib   # name==version lines from the lock

(``-P``: the script's own folder stays off ``sys.path``, where ``selectors.py`` would shadow the standard
library's.)
"""

from __future__ import annotations

import datetime
import platform
import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements" / "lock.txt"
KEY_PACKAGES = ("torch", "warp-lang", "mujoco", "mujoco-warp", "rsl-rl-lib", "tensordict", "gymnasium", "numpy")
"""The packages whose versions can change a figure (simulation, learning, numerics)."""

_PIN = re.compile(r"^([A-Za-z0-9._-]+)==([^\s;#]+)\s*(?:;\s*([^#]+?))?\s*(?:#.*)?$")


def canonical(name: str) -> str:
    """PEP 503 normalised project name (``GitPython`` -> ``gitpython``, ``ml_dtypes`` -> ``ml-dtypes``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def locked_pins(text: str) -> dict[str, str]:
    """name -> version of every ``name==version`` line of a pip-compile output that applies here."""
    pins = {}
    for line in text.splitlines():
        m = _PIN.match(line.strip())
        if not m:
            continue
        if m.group(3) is not None:
            from packaging.markers import Marker

            if not Marker(m.group(3)).evaluate():
                continue
        pins[canonical(m.group(1))] = m.group(2)
    return pins


def package_versions(names: tuple[str, ...] = KEY_PACKAGES) -> dict[str, str | None]:
    """Installed version of each package (None where it is not installed)."""
    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_commit(root: Path = ROOT) -> str | None:
    """HEAD of the checkout, with "+dirty" when tracked files differ from it; outside git (the GPU host
    gets a copy of the tree, not the repository) the ``ORSO_COMMIT`` environment variable, else None."""
    import os

    if os.environ.get("ORSO_COMMIT"):
        return os.environ["ORSO_COMMIT"]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=7", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def device_name(device: str | None = None) -> str:
    """The card (``NVIDIA H200``) for a CUDA device, else the CPU and its core count."""
    if device is not None and str(device).startswith("cuda"):
        import torch

        return torch.cuda.get_device_name(torch.device(device))
    import os

    return f"CPU {platform.machine()} ({os.cpu_count()} cores)"


def provenance(device: str | None = None) -> dict:
    """The record that goes beside a result: date (UTC), commit, device, Python and key versions."""
    return {
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "commit": git_commit(),
        "device": device_name(device),
        "python": platform.python_version(),
        "versions": package_versions(),
    }


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "pins":
        pins = locked_pins(LOCK.read_text())
        missing = [n for n in sys.argv[2:] if canonical(n) not in pins]
        if missing:
            sys.exit(f"not in {LOCK}: {', '.join(missing)}")
        print("\n".join(f"{n}=={pins[canonical(n)]}" for n in sys.argv[2:]))
    else:
        sys.exit("usage: python3 -P orso_warp/provenance.py pins NAME [NAME ...]")
