"""Checkpoint sizes with and without ``checkpoint.compact`` (issue 23): a small cartpole run per bank,
then each file the run writes (state.pt, arms/<k>.pt) serialised both ways.

``torch.save`` writes a tensor's whole storage, so a slice of a stacked buffer (the batched bank's
per-arm views, its optimizer state) carries every other arm's numbers; ``compact`` clones such slices.
Since 546d49d the batched bank's ``from_flat`` returns tensors of their own anyway; the row "batched,
views" puts back its earlier views (the state the issue measured) to show what ``compact`` saves alone.

    python experiments/bench_checkpoint.py [--num-envs 16] [--candidates rewards/cartpole]
"""

from __future__ import annotations

import argparse
import io
import tempfile
from pathlib import Path

import torch

from orso_warp import checkpoint
from orso_warp.arms import PPOConfig
from orso_warp.orso import Orso, OrsoConfig
from orso_warp.stacked_models import StackedActorCritic


def _view_from_flat(self: StackedActorCritic, name: str, shape: tuple[int, ...], seg: torch.Tensor) -> torch.Tensor:
    """``from_flat`` as a view of the stacked storage (its stored, padded shape cut back)."""
    stored = self.stored[name]
    if name.endswith("weight") and len(shape) == 2:
        return seg.view(stored)[: shape[1], : shape[0]].t()
    if name.endswith("bias"):
        return seg[: shape[0]]
    return seg.view(shape)


def size(obj: dict) -> int:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.tell()


def tensor_bytes(obj) -> int:
    """The numbers a checkpoint holds (each tensor's own bytes): what an ideal file is close to."""
    if isinstance(obj, torch.Tensor):
        return obj.nbytes
    if isinstance(obj, dict):
        return sum(tensor_bytes(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(tensor_bytes(v) for v in obj)
    return 0


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--candidates", default=str(Path(__file__).parents[1] / "rewards" / "cartpole"))
    args = p.parse_args()
    print("| bank | file | tensors | torch.save as is | compacted (written) |\n|---|---|---|---|---|")
    for bank, views in (("stock", False), ("batched", False), ("batched", True)):
        if views:  # from_flat as before 546d49d: views into the stacked (K, P) Adam moments
            StackedActorCritic.from_flat = _view_from_flat
        with tempfile.TemporaryDirectory() as tmp:
            cfg = OrsoConfig(task="cartpole", candidates=args.candidates, selector="round_robin", bank=bank,
                             num_envs=args.num_envs, n_iters=2, budget=1.0, iters_per_step=1, device="cpu",
                             run_dir=str(Path(tmp) / "run"), progress=False, record_episodes=0, eval_episodes=0,
                             validation_envs=4, validation_steps=5, ppo=PPOConfig(num_steps_per_env=8))
            run = Orso(cfg)
            run.run()
            files = {"state.pt": run.state_dict(), "arms/0.pt": run.arm_checkpoint(0)}
            for name, obj in files.items():
                written = checkpoint.save(Path(tmp) / "c.pt", obj).stat().st_size
                print(f"| {bank}{', views' if views else ''} (K={run.K}) | {name} | {tensor_bytes(obj) / 1e6:.2f} MB | {size(obj) / 1e6:.2f} MB "
                      f"| {written / 1e6:.2f} MB |")
            run.close()


if __name__ == "__main__":
    main()
