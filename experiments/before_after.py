"""One human-reward training's learning curve, written so that two versions of the code can be compared.

Issue 21 changed what the locomotion tasks feed the policy and the reward (per-joint quantities in
actuator order, projected gravity) and how a step's utility is measured; the human-reward ant and
humanoid must learn at least as fast after the change as before. This script runs on whichever
``orso_warp`` is first on PYTHONPATH, so the same file trains the old tree (``git archive`` of the
earlier commit) and the new one on the same card:

    PYTHONPATH=$PWD python experiments/before_after.py --task ant --label after --out after_ant.json
    PYTHONPATH=/tmp/before python experiments/before_after.py --task ant --label before --out before_ant.json

The curve is the utility of each selection step (the task metric, m/s toward the target for ant and
humanoid) against env steps, read back from the run's history.jsonl. Both versions measure speed
toward the target; before the change it was averaged over finished episodes, after it over every
stable control step, so late in training (few falls) the two agree and early they may differ.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import orso_warp
from orso_warp.orso import Orso, OrsoConfig
from orso_warp.provenance import provenance


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", required=True)
    p.add_argument("--label", required=True, help="before or after: stored in the result")
    p.add_argument("--n-iters", type=int, default=300)
    p.add_argument("--iters-per-step", type=int, default=5)
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bank", default="batched", help="batched or stock (issue 18 compares the two banks' curves)")
    p.add_argument("--precision", default="fp32", choices=("fp32", "tf32", "bf16"),
                   help="the learners' matmuls, OrsoConfig.learner_precision (issue 18's TF32 and bf16 checks)")
    p.add_argument("--compile", action="store_true", help="learner_compile (issue 18: the torch.compile'd learner's curve)")
    p.add_argument("--stop-after-s", type=float, default=None, help="stop cleanly after this long (the curve so far is kept)")
    p.add_argument("--run-dir", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--commit", required=True, help="the commit of the tree on PYTHONPATH (device copies have no .git)")
    p.add_argument("--collect-only", action="store_true",
                   help="write the curve of an existing run folder (one stopped by a time limit) without training")
    a = p.parse_args()
    wanted = dict(task=a.task, baseline="human", n_iters=a.n_iters, budget=1.0, iters_per_step=a.iters_per_step,
                  num_envs=a.num_envs, seed=a.seed, run_dir=a.run_dir, record_episodes=0, eval_episodes=0,
                  bank=a.bank, learner_precision=a.precision, progress=False, stop_after_s=a.stop_after_s,
                  learner_compile=a.compile, reward_compile=False)  # (explicit: not the device's defaults)
    # The older tree's config lacks some fields (eval_episodes, progress): pass only what it knows.
    known = {f.name for f in dataclasses.fields(OrsoConfig)}
    t0 = time.time()
    summary = {} if a.collect_only else Orso(OrsoConfig(**{k: v for k, v in wanted.items() if k in known})).run()
    wall = time.time() - t0
    rows = [json.loads(line) for line in (Path(a.run_dir) / "history.jsonl").read_text().splitlines() if line]
    curve = [[r["env_steps"], r["utility"][0]] for r in rows]
    src = Path(orso_warp.__file__).resolve().parent
    # The run's own records: what it trained with and on which card (the collecting process may not know).
    run_cfg = json.loads((Path(a.run_dir) / "config.json").read_text())
    prov_file = Path(a.run_dir) / "provenance.json"
    prov = json.loads(prov_file.read_text()) if prov_file.is_file() else provenance()
    budget = run_cfg["n_iters"] * run_cfg["num_envs"] * run_cfg["ppo"]["num_steps_per_env"]
    result = {"task": a.task, "label": a.label, "seed": a.seed, "bank": a.bank, "learner_precision": run_cfg.get("learner_precision", "fp32"),
              "learner_compile": run_cfg.get("learner_compile", False),
              "num_envs": run_cfg["num_envs"], "n_iters": run_cfg["n_iters"],
              "iters_per_step": a.iters_per_step, "wall_time_s": None if a.collect_only else round(wall, 1),
              "complete": bool(curve) and curve[-1][0] >= budget, "curve": curve,
              "final_task_score": summary.get("task_score"), "orso_warp_path": str(src),
              "commit": a.commit, "config_fields_dropped": sorted(set(wanted) - known),
              "provenance": prov}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(result, indent=1))
    print(a.task, a.label, "final", curve[-1] if curve else None, "wall", round(wall, 1))


if __name__ == "__main__":
    main()
