"""The installed set is the locked set (requirements/lock.txt), and the lock fits pyproject.toml.

`make install` runs this file right after installing, so a machine that resolved anything else (an
unlocked upgrade, a package left in a reused environment) fails at install time, naming each package.
torch is the one package the lock leaves out (chosen per machine: CPU or CUDA build); it is checked
against pyproject.toml's range instead.
"""

from __future__ import annotations

import tomllib
from importlib import metadata

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

from orso_warp.provenance import LOCK, ROOT, locked_pins


def project_requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = project["dependencies"] + project["optional-dependencies"]["test"]
    return [r for r in map(Requirement, reqs) if r.marker is None or r.marker.evaluate()]


def test_locked_pins_parse():
    assert locked_pins("a-b==1.2.3  # via x\nc==2 ; python_version < '3'\n# d==1\n") == {"a-b": "1.2.3"}


def test_lock_covers_pyproject():
    """Every direct dependency but torch is pinned, inside pyproject.toml's range (a lock not
    re-made after editing pyproject.toml fails here)."""
    pins = locked_pins(LOCK.read_text())
    problems = []
    for req in project_requirements():
        name = canonicalize_name(req.name)
        if name == "torch":
            assert name not in pins, "torch must stay out of the lock (it is chosen per machine)"
            continue
        if name not in pins:
            problems.append(f"{req.name}: not in {LOCK.name} (run `make lock`)")
        elif not req.specifier.contains(pins[name], prereleases=True):
            problems.append(f"{req.name}=={pins[name]} is outside pyproject.toml's {req.specifier}")
    assert not problems, "\n".join(problems)


def test_installed_versions_are_the_locked_ones():
    try:
        metadata.version("orso-warp")
    except metadata.PackageNotFoundError:
        pytest.skip("orso-warp is not installed in this environment (not a `make install` venv)")
    drift = []
    for name, version in sorted(locked_pins(LOCK.read_text()).items()):
        try:
            installed = metadata.version(name)
        except metadata.PackageNotFoundError:
            drift.append(f"{name}: locked {version}, not installed")
            continue
        if Version(installed) != Version(version):
            drift.append(f"{name}: locked {version}, installed {installed}")
    torch_req = next(r for r in project_requirements() if r.name == "torch")
    torch_version = Version(metadata.version("torch")).base_version
    if not torch_req.specifier.contains(torch_version):
        drift.append(f"torch {torch_version} is outside pyproject.toml's {torch_req.specifier}")
    assert not drift, "installed set differs from requirements/lock.txt (run `make install`):\n" + "\n".join(drift)
