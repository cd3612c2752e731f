"""One ORSO run that checks, after every PPO update, that every rank holds the same parameters.

Run by tests/test_distributed.py under torchrun, or imported and called in one process
(``run_and_record``). Each rank writes OUT/rank<r>.json: the allocations and utilities it saw, how
many parameter checks it made and the largest difference it found between its arms and rank 0's.

    torchrun --nproc-per-node 2 tests/dist_worker.py --runs runs.json
    torchrun --nproc-per-node 2 tests/dist_worker.py --resume RUN_DIR --out OUT
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import torch

from orso_warp import distributed
from orso_warp.orso import Orso, OrsoConfig


def arm_vector(run: Orso) -> torch.Tensor:
    """Every arm's actor and critic state (weights and normaliser) as one float64 vector."""
    parts = []
    for k in range(run.K):
        sd = run.bank.arm_state_dict(k)
        for net in ("actor_state_dict", "critic_state_dict"):
            parts += [t.detach().double().reshape(-1).cpu() for t in sd[net].values()]
    return torch.cat(parts)


def run_and_record(cfg: OrsoConfig | None, out: Path, resume: str | None = None) -> dict:
    """Run to the end with the parameter check after every update; returns (and writes) this rank's record."""
    run = Orso.resume(resume) if resume else Orso(cfg)
    checks = {"count": 0, "max_diff": 0.0}
    update_stats = run.bank.update_stats  # the loop reads each update's numbers through it, once per update

    def checked_update_stats() -> dict:
        losses = update_stats()
        vecs = distributed.all_gather_object(arm_vector(run))
        checks["count"] += 1
        checks["max_diff"] = max([checks["max_diff"], *(float((v - vecs[0]).abs().max()) for v in vecs)])
        return losses

    run.bank.update_stats = checked_update_stats
    summary = run.run()
    run.close()
    record = {"rank": distributed.rank(), "world_size": distributed.world_size(),
              "allocations": [r["allocation"] for r in run.history], "utilities": [r["utility"] for r in run.history],
              "env_steps": [r["env_steps"] for r in run.history], "param_checks": checks["count"],
              "max_param_diff": checks["max_diff"], "summary": summary}
    out.mkdir(parents=True, exist_ok=True)
    (out / f"rank{distributed.rank()}.json").write_text(json.dumps(record, default=str))
    return record


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--runs", help="JSON file: a list of {config, out, same_worlds}, run one after the other")
    p.add_argument("--resume", help="a run folder to resume instead")
    p.add_argument("--out", help="with --resume: where the rank records go")
    args = p.parse_args()
    if args.resume:
        run_and_record(None, Path(args.out), args.resume)
        return
    for spec in json.loads(Path(args.runs).read_text()):  # one launch (imports, process group) for several runs
        os.environ[distributed.SAME_WORLDS_ENV] = "1" if spec.get("same_worlds") else "0"
        run_and_record(OrsoConfig.from_dict(spec["config"]), Path(spec["out"]))


if __name__ == "__main__":
    main()
