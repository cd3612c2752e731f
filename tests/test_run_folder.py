"""A run folder survives kills, a second process, damaged files, a full disk and signals (issue 23).

Every damage case must end in one line that names the file and what to do, and must never lose a
completed selection step or change results silently. Runs are tiny (cartpole, 16 worlds, a few
iterations) so that the file runs on two CPU cores.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from orso_warp import checkpoint
from orso_warp.arms import PPOConfig
from orso_warp.checkpoint import CheckpointError
from orso_warp.orso import Orso, OrsoConfig
from orso_warp.run_dir import RunDir, RunFolderError

SHIPPED = Path(__file__).parents[1] / "rewards" / "cartpole"


@pytest.fixture(scope="module")
def two_rewards(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("two")
    for name in ("human", "upright_exp"):
        shutil.copyfile(SHIPPED / f"{name}.py", folder / f"{name}.py")
    return folder


def tiny_cfg(run_dir: Path, candidates: Path, **kw) -> OrsoConfig:
    base = dict(task="cartpole", candidates=str(candidates), selector="round_robin", num_envs=16, n_iters=4,
                budget=1.0, iters_per_step=1, device="cpu", run_dir=str(run_dir), progress=False,
                record_episodes=0, eval_episodes=0, validation_envs=4, validation_steps=5,
                ppo=PPOConfig(num_steps_per_env=8))
    return OrsoConfig(**(base | kw))


def cli_args(run_dir: Path, candidates: Path, n_iters: int = 4) -> list[str]:
    return ["train", "--task", "cartpole", "--candidates", str(candidates), "--selector", "round_robin",
            "--num-envs", "16", "--n-iters", str(n_iters), "--budget", "1", "--iters-per-step", "1", "--device", "cpu",
            "--no-progress", "--record-episodes", "0", "--eval-episodes", "0", "--validation-envs", "4",
            "--validation-steps", "5", "--ppo.num-steps-per-env", "8", "--preset", "gpu", "--run-dir", str(run_dir)]


def start_cli(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "orso_warp.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def wait_for(cond, proc: subprocess.Popen, timeout: float = 300.0) -> None:
    deadline = time.time() + timeout
    while not cond():
        assert proc.poll() is None, f"the run ended early: {proc.communicate()}"
        assert time.time() < deadline, "timed out"
        time.sleep(0.02)


def history_rows(rd: Path) -> int:
    h = rd / "history.jsonl"
    return h.read_text().count("\n") if h.is_file() else 0


@pytest.fixture(scope="module")
def finished(tmp_path_factory, two_rewards) -> Path:
    """A finished run of two arms (both trained: round robin); tests damage copies of it."""
    rd = tmp_path_factory.mktemp("finished") / "run"
    Orso(tiny_cfg(rd, two_rewards)).run()
    return rd


@pytest.fixture
def copy(finished, tmp_path) -> Path:
    dst = tmp_path / "copy"
    shutil.copytree(finished, dst)
    return dst


def one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert "\n" not in msg, msg
    return msg


# -- checked checkpoints ------------------------------------------------------------------------------
def test_checkpoint_round_trip_compaction_and_damage(tmp_path):
    big = torch.arange(100_000, dtype=torch.float32)
    obj = {"w": big[:1000], "nested": {"n": 3, "t": (big[5:10], "x")}, "rng": torch.get_rng_state()}
    path = checkpoint.save(tmp_path / "c.pt", obj)
    # Only the slices' own numbers are stored: far below the 400 kB of the storage they view.
    assert path.stat().st_size < 20_000
    back = checkpoint.load(path)
    assert torch.equal(back["w"], big[:1000]) and back["nested"]["n"] == 3
    assert checkpoint.FORMAT_KEY not in back

    data = path.read_bytes()
    at = data.find(big[:1000].numpy().tobytes()[:64])
    assert at > 0
    garbled = bytearray(data)
    garbled[at + 40] ^= 0xFF  # one weight changed: torch.load itself does not notice
    path.write_bytes(bytes(garbled))
    with pytest.raises(CheckpointError, match="c.pt is damaged \\(checksum mismatch\\): restore it") as e:
        checkpoint.load(path)
    one_line(e)
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="c.pt is damaged \\(unreadable") as e:
        checkpoint.load(path)
    one_line(e)
    torch.save({"w": big[:10].clone()}, path)
    with pytest.raises(CheckpointError, match="has no checksum"):
        checkpoint.load(path)


def test_damaged_state_is_named_on_resume(copy):
    state = copy / "state.pt"
    data = state.read_bytes()
    state.write_bytes(data[:1000])  # truncated
    with pytest.raises(CheckpointError, match=f"{state} is damaged \\(unreadable") as e:
        Orso.resume(copy)
    one_line(e)
    garbled = bytearray(data)
    for i in range(len(data) // 2, len(data) // 2 + 64):  # the middle of the file: tensor data
        garbled[i] ^= 0x55
    state.write_bytes(bytes(garbled))
    with pytest.raises(CheckpointError, match=f"{state} is damaged"):
        Orso.resume(copy)
    state.unlink()
    with pytest.raises(CheckpointError, match=f"{state} is missing: restore it"):  # never a restart from 0
        Orso.resume(copy)
    assert history_rows(copy) == 4  # the history is untouched


def test_damaged_history_config_and_changed_sizes_are_named(copy):
    history = copy / "history.jsonl"
    lines = history.read_text().splitlines(keepends=True)
    history.write_text(lines[0] + '{"step": 1, "gar' + "\n" + "".join(lines[2:]))
    with pytest.raises(RunFolderError, match=f"{history} line 2 is damaged") as e:
        Orso.resume(copy)
    one_line(e)
    history.write_text("".join(lines))

    config = copy / "config.json"
    good = config.read_text()
    config.write_text(good[:-20])
    with pytest.raises(RunFolderError, match=f"{config} is not valid JSON") as e:
        Orso.resume(copy)
    one_line(e)
    for change, text in [({"no_such_knob": 1}, "unknown field no_such_knob"),
                         ({"num_envs": 32}, "num_envs is 32 but .*state.pt was written with 16"),
                         ({"ppo": json.loads(good)["ppo"] | {"hidden_dims": [8, 8]}}, "ppo.hidden_dims")]:
        config.write_text(json.dumps(json.loads(good) | change))
        with pytest.raises(ValueError, match=text) as e:
            Orso.resume(copy)
        one_line(e)
    config.write_text(good)


def test_cut_last_history_line_is_the_unfinished_step(copy):
    """A kill mid-append leaves a last line without its newline: that row is dropped, nothing else."""
    history = copy / "history.jsonl"
    text = history.read_text()
    lines = text.splitlines(keepends=True)
    state = checkpoint.load(copy / "state.pt")
    assert state["step_index"] == len(lines) == 4
    history.write_text(text + '{"step": 4, "allo')
    run = Orso.resume(copy)
    assert len(run.history) == 4
    run.close()


def test_resume_flags_applied_where_safe_else_refused(copy, capsys):
    from orso_warp.cli import main

    with pytest.raises(SystemExit) as e:
        main(["train", "--resume", str(copy), "--num-envs", "32", "--seed", "3"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--resume cannot change num_envs (run: 16, given: 32), seed (run: 0, given: 3)" in err
    assert "Traceback" not in err
    run = Orso.resume(copy, budget=2.0)  # a larger budget: four more steps
    summary = run.run()
    assert summary["selection_steps"] == 8 and history_rows(copy) == 8
    assert json.loads((copy / "config.json").read_text())["budget"] == 2.0  # kept for the next resume


def test_record_an_arm_with_state_damaged_and_a_damaged_arm(copy):
    from orso_warp.record import record_run_dir

    (copy / "summary.json").unlink()  # the current round then comes from state.pt (damaged) or the folders
    (copy / "state.pt").write_bytes(b"garbage")
    paths = record_run_dir(copy, arm="1", episodes=1, device="cpu")
    assert len(paths) == 1 and paths[0].name.startswith("arm1_upright_exp")
    arm = copy / "arms" / "1_upright_exp.pt"
    arm.write_bytes(arm.read_bytes()[:-100])
    with pytest.raises(CheckpointError, match=f"{arm} is damaged .*: restore it, or record/export another arm"):
        record_run_dir(copy, arm="1", episodes=1, device="cpu")


# -- start-up -----------------------------------------------------------------------------------------
def test_inputs_are_checked_before_the_folder_is_touched(tmp_path, two_rewards):
    for kw, text in [({"selector": "thompson"}, "unknown selector"),
                     ({"selector_args": {"no_such": 1.0}}, "unknown constants"),
                     ({"task": str(tmp_path / "bad_task.py")}, "bad_task.py failed to import: RuntimeError: oops"),
                     ({"candidates": str(tmp_path / "no_such")}, "candidate folder not found: .*no_such"),
                     ({"candidates": str(tmp_path / "empty")}, "no reward candidates \\(\\*.py\\) in .*empty")]:
        (tmp_path / "bad_task.py").write_text("raise RuntimeError('oops')\n")
        (tmp_path / "empty").mkdir(exist_ok=True)
        rd = tmp_path / f"r{len(text)}"
        with pytest.raises(ValueError, match=text):
            Orso(tiny_cfg(rd, **{"candidates": two_rewards} | kw))
        assert not rd.exists()


def test_a_failed_start_up_leaves_a_restartable_folder(tmp_path, two_rewards, monkeypatch, caplog):
    """A failure after config.json is written (here: building the env, as a bad MJCF would) leaves no
    run: resume says so and what to do; the same train command starts it again."""
    import orso_warp.orso as orso_mod

    rd = tmp_path / "half"
    with monkeypatch.context() as m:
        m.setattr(orso_mod, "OrsoEnv", lambda *a, **k: (_ for _ in ()).throw(ValueError("bad MJCF")))
        with pytest.raises(ValueError, match="bad MJCF"):
            Orso(tiny_cfg(rd, two_rewards))
    assert (rd / "config.json").is_file() and not (rd / "started").exists()
    with pytest.raises(RunFolderError, match="never finished starting .* start it again with orso-warp train") as e:
        Orso.resume(rd)
    one_line(e)
    summary = Orso(tiny_cfg(rd, two_rewards)).run()
    assert summary["selection_steps"] == 4
    assert "never finished starting" in caplog.text
    with pytest.raises(FileExistsError, match="already holds a run"):
        Orso(tiny_cfg(rd, two_rewards))


def test_kill_during_start_up_then_start_again(tmp_path, two_rewards):
    rd = tmp_path / "killed"
    proc = start_cli(cli_args(rd, two_rewards))
    wait_for(lambda: (rd / "config.json").is_file(), proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (rd / "started").exists(), "the kill must land inside the start-up"
    out = subprocess.run([sys.executable, "-m", "orso_warp.cli", *cli_args(rd, two_rewards)], capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "never finished starting" in out.stderr and history_rows(rd) == 4


def test_resume_from_the_start_up_checkpoint_equals_a_fresh_run(tmp_path, two_rewards):
    """The start-up writes the first state.pt: a run killed before its first step resumes from it to
    the same history as a run never interrupted."""
    fresh = tiny_cfg(tmp_path / "fresh", two_rewards, selector="d3rb")
    Orso(fresh).run()
    Orso(tiny_cfg(tmp_path / "later", two_rewards, selector="d3rb")).close()  # started, never stepped
    Orso.resume(tmp_path / "later").run()
    a, b = (RunDir(tmp_path / n).read_history() for n in ("fresh", "later"))
    assert [r["allocation"] for r in a] == [r["allocation"] for r in b]
    utilities = [[[np.nan if u is None else u for u in r["utility"]] for r in rows] for rows in (a, b)]
    np.testing.assert_allclose(*utilities, rtol=1e-5)


# -- one process per folder, signals ------------------------------------------------------------------
def test_second_process_is_refused_and_sigterm_stops_cleanly(tmp_path, two_rewards):
    rd = tmp_path / "busy"
    proc = start_cli(cli_args(rd, two_rewards, n_iters=400))
    wait_for(lambda: history_rows(rd) >= 1, proc)
    with pytest.raises(RunFolderError, match=f"{rd} is in use by pid {proc.pid} on ") as e:
        Orso.resume(rd)
    one_line(e)
    from orso_warp.record import record_run_dir

    with pytest.raises(RunFolderError, match=f"in use by pid {proc.pid}"):
        record_run_dir(rd, arm="0", device="cpu")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signal.SIGTERM
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    steps = history_rows(rd)
    assert line == (f"orso-warp: stopped by SIGTERM: the checkpoint after selection step {steps - 1} is kept; "
                    f"resume with: orso-warp train --resume {rd}")
    assert checkpoint.load(rd / "state.pt")["step_index"] == steps  # the step in progress was finished
    assert (rd / "lock").read_text() == ""  # released: the next process finds no holder


def test_stop_at_once_right_after_the_rename_names_the_new_checkpoint(tmp_path, two_rewards, monkeypatch):
    """A second signal can land inside ``save`` after state.pt was replaced but before ``saved_steps``
    follows (Python runs the handler right after the rename returns): the line names the checkpoint on
    disk, not the one before it; a signal before the rename names the one before."""
    from orso_warp import run_dir

    run = Orso(tiny_cfg(tmp_path / "race", two_rewards))
    run.selection_step()
    run.save()
    assert run.saved_steps == 1 and "after selection step 0 is kept" in run.stopped("SIGINT")["message"]
    lines = []
    real_replace = run_dir.os.replace

    def replace_then_signal(src, dst):
        lines.append(("before", run.stopped("SIGINT")["message"]))
        real_replace(src, dst)
        if Path(dst) == run.rd.state:
            lines.append(("after", run.stopped("SIGINT")["message"]))

    monkeypatch.setattr(run_dir.os, "replace", replace_then_signal)
    run.selection_step()
    run.save()
    run.close()
    before = next(line for when, line in lines if when == "before")
    after = next(line for when, line in lines if when == "after")
    assert "after selection step 0 is kept" in before  # the new state.pt is not there yet
    assert "after selection step 1 is kept" in after  # it is: saved_steps still says 1, the file says 2
    assert checkpoint.load(run.rd.state)["step_index"] == 2


def test_double_sigint_stops_at_once_and_resume_goes_on(tmp_path, two_rewards):
    rd = tmp_path / "int"
    proc = start_cli(cli_args(rd, two_rewards, n_iters=400))
    wait_for(lambda: history_rows(rd) >= 2, proc)
    proc.send_signal(signal.SIGINT)
    # The second once the first was seen (run.log has its warning): mid-step, so it stops at once.
    wait_for(lambda: "send it again to stop at once" in (rd / "run.log").read_text(), proc, timeout=30)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signal.SIGINT and "Traceback" not in err and "Exception ignored" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("orso-warp: stopped by SIGINT: the checkpoint after selection step"), err
    assert last.endswith(f"is kept; resume with: orso-warp train --resume {rd}")
    assert err.count("orso-warp: stopped by") == 1
    assert not list(rd.rglob("*.tmp")) and (rd / "lock").read_text() == ""  # cleaned up, folder given back
    saved = checkpoint.load(rd / "state.pt")["step_index"]
    assert f"selection step {saved - 1} is kept" in last  # the line names the checkpoint on disk
    run = Orso.resume(rd, budget=(saved + 1) / 400)  # one more step, then the end
    assert run.run()["selection_steps"] == saved + 1


def test_a_stale_lock_is_reported_and_taken_over(copy, caplog):
    (copy / "lock").write_text("pid 999999 on gone-host (train, since 2026-01-01 00:00:00)\n")
    run = Orso.resume(copy)
    assert "taking over the lock left by pid 999999 on gone-host" in caplog.text
    assert f"pid {os.getpid()}" in (copy / "lock").read_text()
    run.close()
    assert (copy / "lock").read_text() == ""


# -- a full disk ----------------------------------------------------------------------------------------
def test_disk_full_names_the_file_keeps_the_last_checkpoint(tmp_path, two_rewards, monkeypatch):
    rd = tmp_path / "full"
    run = Orso(tiny_cfg(rd, two_rewards))
    real = Path.write_bytes
    writes = {"n": 0}

    def full_disk(self: Path, data) -> int:
        if self.name == "state.pt.tmp":
            writes["n"] += 1
            if writes["n"] == 3:  # (the start-up's was written before the patch) steps 0 and 1 written; step
                # 2's: half, then the disk is full
                real(self, bytes(data)[: len(data) // 2])
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", full_disk)
    with pytest.raises(OSError, match=f"cannot write {rd / 'state.pt'}: No space left on device "
                                      "\\(the previous file is kept\\)"):
        run.run()
    monkeypatch.undo()
    run.close()
    assert not list(rd.rglob("*.tmp"))
    assert checkpoint.load(rd / "state.pt")["step_index"] == 2 and run.saved_steps == 2
    assert Orso.resume(rd).run()["selection_steps"] == 4
