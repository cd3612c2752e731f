"""One ORSO run over 2 processes (torchrun, gloo, CPU): small cartpole runs, a few worlds and iterations.

What a 2-process run over 2N distinct worlds cannot share with a 1-process run over 2N worlds is its
random streams: each rank seeds its worlds, action noise and minibatches with its own seed, and (as in
rsl-rl's multi-GPU PPO) normalises advantages over its own rollout. Their utilities agree in
distribution, not in value, and a small run is far too noisy to test that. What the reductions must
guarantee is exact: the distributed update equals the one-process update on the union of the ranks'
data. So the ranks are made to simulate the same N worlds with the same streams (the test hook
``distributed.SAME_WORLDS_ENV``): the union is N worlds twice, whose gradients, KL, normaliser moments
and metric sums are those of the N worlds, and the 2-process run must reproduce the 1-process
N-world run: the same allocations, the same utilities to 1e-6 relative (float rounding of the
merges; they come out equal), twice the env steps. The distinct-world run is checked for what it
must share: one decision per step on both ranks, identical parameters after every update, one
history, the env-step accounting of a 1-process 2N-world run, and resumes after kills.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from orso_warp import distributed
from orso_warp.arms import PPOConfig
from orso_warp.orso import Orso, OrsoConfig

ROOT = Path(__file__).parents[1]
WORKER = Path(__file__).parent / "dist_worker.py"
TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2"]
SHIPPED = ROOT / "rewards" / "cartpole"
N = 16
"""Worlds per rank."""


def small_cfg(run_dir: Path, candidates: Path, **kw) -> OrsoConfig:
    base = dict(task="cartpole", candidates=str(candidates), num_envs=N, n_iters=4, budget=1.0, iters_per_step=1,
                device="cpu", run_dir=str(run_dir), progress=False, record_episodes=0, eval_episodes=0,
                validation_envs=8, validation_steps=10,
                ppo=PPOConfig(num_steps_per_env=8, hidden_dims=(32, 32), num_learning_epochs=2, num_mini_batches=2))
    return OrsoConfig(**(base | kw))


def env() -> dict:
    e = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]), OMP_NUM_THREADS="1")
    e.pop(distributed.SAME_WORLDS_ENV, None)
    return e


def utilities(rows: list) -> np.ndarray:
    return np.array([[np.nan if u is None else u for u in r] for r in rows], dtype=float)


def records(out: Path) -> list[dict]:
    return [json.loads((out / f"rank{r}.json").read_text()) for r in range(2)]


def history(rd: Path) -> list[dict]:
    return [json.loads(line) for line in (rd / "history.jsonl").read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def candidates(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("cands")
    for name in ("human", "action_cost_only", "tilt_seeker"):
        (folder / f"{name}.py").write_text((SHIPPED / f"{name}.py").read_text())
    return folder


@pytest.fixture(scope="module")
def cases(tmp_path_factory, candidates) -> dict[str, tuple[OrsoConfig, Path]]:
    """The runs of the one torchrun launch below: {name: (config, records folder)}."""
    tmp = tmp_path_factory.mktemp("dist")
    return {
        "same_stock_single": (small_cfg(tmp / "r_same_stock", candidates, eval_episodes=2), tmp / "o_same_stock"),
        "same_batched_split": (small_cfg(tmp / "r_same_batched", candidates, bank="batched", mode="split",
                                         num_blocks=4), tmp / "o_same_batched"),
        "distinct": (small_cfg(tmp / "r_distinct", candidates, n_iters=10), tmp / "o_distinct"),
        "distinct_batched_split": (small_cfg(tmp / "r_distinct_batched", candidates, bank="batched", mode="split",
                                             num_blocks=4, n_iters=4), tmp / "o_distinct_batched"),
    }


@pytest.fixture(scope="module")
def two_ranks(cases, tmp_path_factory) -> dict[str, list[dict]]:
    """One torchrun launch (2 processes) running every case in turn; {name: [rank 0's record, rank 1's]}."""
    spec = [{"config": cfg.to_dict(), "out": str(out), "same_worlds": name.startswith("same")}
            for name, (cfg, out) in cases.items()]
    runs = tmp_path_factory.mktemp("spec") / "runs.json"
    runs.write_text(json.dumps(spec))
    proc = subprocess.run([*TORCHRUN, str(WORKER), "--runs", str(runs)], env=env(), capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return {name: records(out) for name, (_, out) in cases.items()}


@pytest.mark.parametrize("case", ["same_stock_single", "same_batched_split"])
def test_two_ranks_on_the_same_worlds_reproduce_one_process(two_ranks, cases, case, tmp_path):
    """The reductions are exact: 2 ranks simulating the same N worlds = 1 process on N worlds."""
    from dist_worker import run_and_record

    cfg, _ = cases[case]
    one = run_and_record(replace(cfg, run_dir=str(tmp_path / "one")), tmp_path / "out")
    for rec in two_ranks[case]:
        assert rec["world_size"] == 2
        assert rec["allocations"] == one["allocations"]
        np.testing.assert_allclose(utilities(rec["utilities"]), utilities(one["utilities"]), rtol=1e-6)
        assert rec["env_steps"] == [2 * s for s in one["env_steps"]]
        assert rec["param_checks"] == len(one["allocations"]) and rec["max_param_diff"] == 0.0
    assert two_ranks[case][0]["summary"]["best"]["eval"] == one["summary"]["best"]["eval"]


@pytest.mark.parametrize("case", ["distinct", "distinct_batched_split"])
def test_two_ranks_one_decision_one_history(two_ranks, cases, case):
    """Distinct worlds per rank (what makes the reductions matter: without them the ranks' arms and
    utilities drift apart): the same selections and utilities on both ranks, identical arms after every
    update, one history.jsonl (rank 0's), and the env steps of a 1-process run over 2N worlds."""
    cfg, _ = cases[case]
    r0, r1 = two_ranks[case]
    assert r0["allocations"] == r1["allocations"]
    np.testing.assert_array_equal(utilities(r0["utilities"]), utilities(r1["utilities"]))
    assert r0["param_checks"] == r1["param_checks"] == len(r0["allocations"]) == cfg.n_iters
    assert r0["max_param_diff"] == r1["max_param_diff"] == 0.0
    rows = history(Path(cfg.run_dir))
    assert [r["allocation"] for r in rows] == r0["allocations"]  # written once, by rank 0
    assert [r["step"] for r in rows] == list(range(cfg.n_iters))
    per_iter = 2 * N * cfg.ppo.num_steps_per_env
    assert r0["env_steps"] == [per_iter * (i + 1) for i in range(cfg.n_iters)]
    assert r0["summary"]["env_steps"] == r0["summary"]["budget_env_steps"] == cfg.n_iters * per_iter
    state = torch.load(Path(cfg.run_dir) / "state.pt", weights_only=False)
    assert state["world_size"] == 2 and len(state["other_ranks"]) == 1
    assert json.loads((Path(cfg.run_dir) / "provenance.json").read_text())["world_size"] == 2
    # The ranks simulate different worlds: their parked sim states differ.
    assert not torch.equal(state["env_state"]["sim/qpos"], state["other_ranks"][0]["env_state"]["sim/qpos"])


def _worker_pids(launcher: int) -> dict[int, int]:
    """{rank: pid} of a torchrun launcher's worker processes."""
    out = {}
    for child in Path(f"/proc/{launcher}/task").glob("*/children"):
        for pid in child.read_text().split():
            environ = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
            ranks = [e for e in environ if e.startswith(b"RANK=")]
            if ranks:
                out[int(ranks[0][5:])] = int(pid)
    return out


def _launch(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([*TORCHRUN, *args], env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _kill_after(proc: subprocess.Popen, rd: Path, rows: int, whole_job: bool) -> tuple[int, str]:
    """Once ``rd``'s history has ``rows`` rows: SIGKILL the whole job (the launcher and every worker:
    torchrun starts each worker in its own session) or rank 1 alone; the launcher's exit status and
    stderr once every process of the job has ended."""
    deadline = time.time() + 600
    while time.time() < deadline and not ((rd / "history.jsonl").is_file() and len(history(rd)) >= rows):
        time.sleep(0.05)
    workers = _worker_pids(proc.pid)
    for pid in [proc.pid, *workers.values()] if whole_job else [workers[1]]:
        os.kill(pid, signal.SIGKILL)
    try:
        err = proc.communicate(timeout=120)[1]  # stderr closes once the workers are gone too
    except subprocess.TimeoutExpired:  # the job did not end: end what is left of it, then fail
        for pid in [proc.pid, *workers.values()]:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        raise
    return proc.returncode, err


def test_resume_after_kills_reproduces_the_run(two_ranks, cases, tmp_path):
    """The whole job SIGKILLed mid-run, resumed, then rank 1 alone SIGKILLed (which ends the whole job:
    torchrun stops rank 0 and fails, naming rank 1), resumed again: the same history as the uninterrupted
    run, the rows written before each kill unchanged. The checkpoints load (written atomically), and a
    1-process resume of the 2-process run is refused."""
    cfg, _ = cases["distinct"]
    killed = tmp_path / "killed"
    runs = tmp_path / "runs.json"
    runs.write_text(json.dumps([{"config": replace(cfg, run_dir=str(killed)).to_dict(), "out": str(tmp_path / "o")}]))
    _kill_after(_launch([str(WORKER), "--runs", str(runs)]), killed, 2, whole_job=True)
    first = history(killed)
    assert 2 <= len(first) <= cfg.n_iters - 4, f"the kill must land early enough: {len(first)} rows"
    state = torch.load(killed / "state.pt", weights_only=False)
    assert len(first) - 1 <= state["step_index"] <= len(first)  # a row is written just before its checkpoint
    with pytest.raises(ValueError, match=r"checkpointed by 2 process\(es\): resume it with as many"):
        Orso.resume(killed)

    resume = ["-m", "orso_warp.cli", "train", "--resume", str(killed)]
    rc, err = _kill_after(_launch(resume), killed, len(first) + 2, whole_job=False)
    assert rc != 0 and "rank      : 1" in err and "SIGKILL" in err, err[-3000:]  # torchrun's report of rank 1
    second = history(killed)
    assert len(first) + 2 <= len(second) < cfg.n_iters, f"the kill must land mid-run: {len(first)}, {len(second)} rows"
    torch.load(killed / "state.pt", weights_only=False)

    # The last resume through the checking worker: the arms stay identical on both ranks after a resume too.
    done = subprocess.run([*TORCHRUN, str(WORKER), "--resume", str(killed), "--out", str(tmp_path / "o3")], env=env(),
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-4000:]
    assert all(r["max_param_diff"] == 0.0 and r["param_checks"] > 0 for r in records(tmp_path / "o3"))
    full, after = two_ranks["distinct"][0], history(killed)
    assert [r["allocation"] for r in after] == full["allocations"]
    np.testing.assert_allclose(utilities([r["utility"] for r in after]), utilities(full["utilities"]), rtol=1e-6)
    for rows in (first, second):
        assert [r["allocation"] for r in rows] == [r["allocation"] for r in after[: len(rows)]]
