"""Time ``write_episode`` on a 1000-step episode of a 20-body model (target: under 1 s on 2 cores).

Usage (repo root): PYTHONPATH=. .venv/bin/python experiments/bench_mcap.py [--steps 1000] [--bodies 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from orso_warp.mcap_log import write_episode
from orso_warp.mcap_read import validate_mcap


def chain_xml(nbodies: int) -> str:
    """A floor and a chain of ``nbodies`` hinged links, alternating capsule/box/cylinder/sphere geoms."""
    shapes = ['type="capsule" fromto="0 0 0 0.2 0 0" size="0.04"', 'type="box" size="0.1 0.03 0.03" pos="0.1 0 0"',
              'type="cylinder" fromto="0 0 0 0.2 0 0" size="0.03"', 'type="sphere" size="0.05" pos="0.1 0 0"']
    body = ""
    for i in reversed(range(nbodies)):
        joint = '<freejoint/>' if i == 0 else '<joint type="hinge" axis="0 0 1"/>'
        pos = "0 0 1" if i == 0 else "0.2 0 0"
        body = f'<body name="link{i}" pos="{pos}">{joint}<geom {shapes[i % 4]}/>{body}</body>'
    return f'<mujoco><worldbody><geom type="plane" size="0 0 1"/>{body}</worldbody></mujoco>'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--bodies", type=int, default=20, help="bodies besides the world")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    mjm = mujoco.MjModel.from_xml_string(chain_xml(args.bodies))
    rng = np.random.default_rng(0)
    n, nb = args.steps, mjm.nbody
    times = np.arange(1, n + 1) * 0.01
    xpos = rng.normal(size=(n, nb, 3))
    xquat = rng.normal(size=(n, nb, 4))
    xquat /= np.linalg.norm(xquat, axis=-1, keepdims=True)
    channels = {
        "/action": {"action": rng.normal(size=(n, mjm.nu or 8))},
        "/reward": {"total": rng.normal(size=n), "progress": rng.normal(size=n), "ctrl_cost": rng.normal(size=n),
                    "alive": np.ones(n)},
        "/task_metric": {"value": np.cumsum(rng.normal(size=n))},
        "/events": {"terminated": np.zeros(n, bool), "truncated": np.arange(n) == n - 1},
    }
    meta = {"task": "bench", "arm": "0", "candidate_code": "def reward(): ...", "config": "{}"}

    with tempfile.TemporaryDirectory() as tmp:
        seconds = []
        for r in range(args.repeats):
            path = Path(tmp) / f"ep{r}.mcap"
            t0 = time.perf_counter()
            write_episode(path, mjm, times, xpos, xquat, channels, meta)
            seconds.append(time.perf_counter() - t0)
        counts = validate_mcap(path)
        size_kb = path.stat().st_size / 1024
    print(f"write_episode: {n} steps x {nb - 1} bodies, {mjm.ngeom} geoms, {size_kb:.0f} KiB, messages {counts}")
    print(f"seconds: best {min(seconds):.3f}, median {sorted(seconds)[len(seconds) // 2]:.3f} "
          f"over {args.repeats} runs")


if __name__ == "__main__":
    main()
