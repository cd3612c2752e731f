"""Process isolation: each candidate runs on recorded states in a forked, resource-limited process.

A small server (``server.py``, started as ``python -I -B``: the ``orso_warp`` package is never imported
there) loads the recorded states once, then forks one child per candidate under rlimits. In the child
the candidate is compiled and called through ``calls.call_reward``, the path training uses, on every
recorded step; its outputs are checked (``outputs.check_step_output``), and so are the method tables
(``integrity``) and the global RNG. Infinite loops, crashes and huge allocations die in the child.
"""

from __future__ import annotations

import faulthandler
import functools
import json
import math
import os
import resource
import select
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from . import integrity
from .calls import call_reward
from .checker import UnsafeCodeError, check_source
from .limits import CallLimits, RewardMemoryError, RewardTimeout
from .outputs import check_step_output, return_problem, short_reason
from .restricted import compile_reward, filename


@dataclass
class ValidationResult:
    """Outcome of running one candidate on the recorded states."""

    ok: bool
    """True when every recorded step produced a valid, finite output."""
    reason: str = ""
    """Why the candidate was rejected (empty when ok); one line, at most ``outputs.MAX_REASON_CHARS``."""
    component_names: list[str] = field(default_factory=list)
    """Component keys the candidate returns (fixed from here on: the in-run guard holds it to them)."""
    reward_mean: float = math.nan
    """Mean total reward over all recorded steps and envs."""
    reward_min: float = math.nan
    reward_max: float = math.nan
    elapsed_s: float = 0.0
    """Wall time of the evaluation (compile plus all steps)."""
    call_ms_max: float = 0.0
    """Slowest single call, ms."""
    retained_mb_max: float = 0.0
    """Most memory a call left allocated after it returned (or grew, see ``limits.CallUsage``), MB."""

    def __post_init__(self) -> None:
        self.reason = short_reason(self.reason)


def describe_exception(e: BaseException, name: str, code: str) -> str:
    """One line: what reward code ``name`` raised, and the line of ``code`` it came from."""
    if isinstance(e, (RewardTimeout, RewardMemoryError, integrity.TamperError)):
        return short_reason(e)
    msg = short_reason(str(e).strip().splitlines()[0], 300) if str(e).strip() else ""
    if isinstance(e, MemoryError) or "can't allocate memory" in msg or "out of memory" in msg.lower():
        return f"memory limit: {type(e).__name__}" + (f": {msg}" if msg else "")
    where = ""
    frames = [f for f in traceback.extract_tb(e.__traceback__) if f.filename == filename(name)]
    if frames and frames[-1].lineno:
        lines = code.splitlines()
        line = lines[frames[-1].lineno - 1].strip() if frames[-1].lineno <= len(lines) else ""
        where = f" (line {frames[-1].lineno}: {line[:120]})"
    return f"raised {type(e).__name__}: {msg}{where}"


def _check_return(out: object, n: int, device: torch.device, names: list[str] | None) -> str | None:
    return return_problem(out, n, device, names) or check_step_output(*out, n, device, names)  # type: ignore[misc]


def batch_of(state: dict[str, torch.Tensor]) -> tuple[int, torch.device]:
    """Env count and device of a recorded state (``actions`` is documented for every task)."""
    ref = state.get("actions")
    if ref is None:
        dims = [v.shape[0] for v in state.values() if isinstance(v, torch.Tensor) and v.dim() > 0]
        ref_n = max(set(dims), key=dims.count)
        ref = next(v for v in state.values() if isinstance(v, torch.Tensor) and v.dim() > 0 and v.shape[0] == ref_n)
    return ref.shape[0], ref.device


def evaluate_reward(
    code: str, name: str, states: list[dict[str, torch.Tensor]], limits: CallLimits | None = None
) -> ValidationResult:
    """Compile and run a candidate on every recorded state in this process (call it in a sandbox)."""
    start = time.perf_counter()
    limits = limits or CallLimits()

    def fail(reason: str) -> ValidationResult:
        return ValidationResult(False, reason, elapsed_s=time.perf_counter() - start)

    try:
        fn = compile_reward(code, name)
    except UnsafeCodeError as e:
        return fail(f"unsafe: {e}")
    except BaseException as e:  # a constant expression can still raise or blow up at exec time
        return fail(describe_exception(e, name, code))
    names: list[str] | None = None
    total, count, lo, hi, call_s, kept = 0.0, 0, math.inf, -math.inf, 0.0, 0.0
    rng = torch.random.get_rng_state()
    for step, state in enumerate(states):
        n, device = batch_of(state)
        try:
            out, usage = call_reward(fn, state, limits, device)
        except BaseException as e:
            return fail(f"{describe_exception(e, name, code)} at recorded step {step}")
        tampered, _ = integrity.check_and_restore()
        if tampered:
            return fail(f"changed {', '.join(tampered[:5])} at recorded step {step} (reward code may not patch torch)")
        if not torch.equal(torch.random.get_rng_state(), rng):
            return fail(f"drew from the global random number generator at recorded step {step}")
        reason = _check_return(out, n, device, names)
        if reason is not None:
            return fail(f"{reason} (recorded step {step})")
        reward, components = out  # type: ignore[misc]
        names = names if names is not None else list(components)
        call_s, kept = max(call_s, usage.elapsed_s), max(kept, usage.retained_mb, usage.grown_mb)
        r = reward.detach().double()
        total, count = total + float(r.sum()), count + r.numel()
        lo, hi = min(lo, float(r.min())), max(hi, float(r.max()))
    if count == 0:
        return fail("no recorded states to evaluate on")
    return ValidationResult(True, "", names or [], total / count, lo, hi, time.perf_counter() - start,
                            1e3 * call_s, kept)  # fmt: skip


# -- the forked child ---------------------------------------------------------------------------
def _vm_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def _limit_self(timeout_s: float, memory_mb: int) -> None:
    # Address space is counted on top of what is already mapped (torch alone maps ~0.6-2 GB).
    limit = _vm_bytes() + memory_mb * 2**20
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    cpu = max(1, math.ceil(timeout_s))
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 1))
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


def _signal_reason(sig: int, timeout_s: float, memory_mb: int) -> str:
    if sig == signal.SIGXCPU:
        return f"killed: CPU time limit ({math.ceil(timeout_s)} s)"
    if sig == signal.SIGXFSZ:
        return "killed: tried to write a file"
    if sig == signal.SIGKILL:
        return f"killed by SIGKILL (memory limit {memory_mb} MB?)"
    return f"crashed: killed by {signal.Signals(sig).name}"


def run_limited(target: Callable[[], ValidationResult], timeout_s: float, memory_mb: int) -> ValidationResult:
    """Run ``target`` in a forked child under rlimits; any way the child dies becomes a rejection."""
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: never return into the caller's stack
        try:
            os.close(read_fd)
            faulthandler.disable()  # an inherited handler would dump the crash into the parent's stderr
            devnull = os.open(os.devnull, os.O_RDWR)
            for fd in (0, 1, 2):
                os.dup2(devnull, fd)
            _limit_self(timeout_s, memory_mb)
            try:
                result = target()
            except BaseException as e:
                result = ValidationResult(False, f"raised {type(e).__name__}: {str(e)[:300]}")
            payload = json.dumps(asdict(result)).encode()
            view = memoryview(payload)
            while view:
                view = view[os.write(write_fd, view) :]
        finally:
            os._exit(0)
    os.close(write_fd)
    deadline = time.monotonic() + timeout_s
    chunks: list[bytes] = []
    timed_out = False
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                timed_out = True
                break
            ready, _, _ = select.select([read_fd], [], [], left)
            if ready:
                chunk = os.read(read_fd, 65536)
                if not chunk:
                    break
                chunks.append(chunk)
    finally:
        os.close(read_fd)
    if timed_out:
        os.kill(pid, signal.SIGKILL)
    _, status = os.waitpid(pid, 0)
    if timed_out:
        return ValidationResult(False, f"timed out after {timeout_s:g} s", elapsed_s=timeout_s)
    if chunks:
        try:
            return ValidationResult(**json.loads(b"".join(chunks)))
        except (ValueError, TypeError):
            pass
    if os.WIFSIGNALED(status):
        return ValidationResult(False, _signal_reason(os.WTERMSIG(status), timeout_s, memory_mb))
    return ValidationResult(False, f"crashed: exited with status {os.waitstatus_to_exitcode(status)} and no result")


# -- the server and its client ------------------------------------------------------------------
def serve(job_path: Path, results_path: Path) -> None:
    """Sandbox server: load the states once, then evaluate each candidate in its own fork."""
    job = json.loads(job_path.read_text())
    torch.set_num_threads(1)  # before any fork: no OpenMP pool to inherit in a broken state
    states = torch.load(job["states_path"], map_location="cpu", weights_only=True)  # no CUDA before fork
    limits = CallLimits(timeout_s=job["timeout_s"], memory_mb=job["memory_mb"], retained_mb=job["memory_mb"])
    for name, code in job["candidates"].items():
        target = functools.partial(evaluate_reward, code, name, states, limits)
        result = run_limited(target, job["timeout_s"], job["memory_mb"])
        with results_path.open("a") as f:  # one line per candidate as it finishes
            f.write(json.dumps({"name": name, **asdict(result)}) + "\n")


def _child_env(home: Path) -> dict[str, str]:
    return {
        "PATH": "/usr/bin:/bin",
        "HOME": str(home),
        "TMPDIR": str(home),
        # integrity.py imports torch._dynamo, whose import makes torch's compile cache folder (default:
        # TMPDIR/torchinductor_<user>): pointed at the run folder itself, which exists, it adds nothing there.
        "TORCHINDUCTOR_CACHE_DIR": str(home),
        "LANG": "C.UTF-8",
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "PYTHONDONTWRITEBYTECODE": "1",
        "PYTHONNOUSERSITE": "1",
    }


def validate_rewards(
    candidates: dict[str, str],
    states_path: Path,
    timeout_s: float = 30,
    memory_mb: int = 2048,
    workdir: Path | None = None,
) -> dict[str, ValidationResult]:
    """Check every candidate statically, then run the survivors in a sandbox process on recorded states.

    ``states_path``: a ``torch.save``d list of state dicts (CPU tensors). ``timeout_s`` and
    ``memory_mb`` apply to each candidate (and to each of its calls). ``workdir`` receives a fresh
    ``validate-*`` run folder (job, results and the server's log); default: the system temp dir.
    """
    results: dict[str, ValidationResult] = {}
    runnable: dict[str, str] = {}
    for name, code in candidates.items():
        try:
            check_source(code)
            runnable[name] = code
        except UnsafeCodeError as e:
            results[name] = ValidationResult(False, f"unsafe: {e}")
    if runnable:
        if not Path(states_path).is_file():
            raise FileNotFoundError(f"recorded states not found: {states_path}")
        if workdir is not None:
            Path(workdir).mkdir(parents=True, exist_ok=True)
        run_dir = Path(tempfile.mkdtemp(prefix="validate-", dir=workdir))
        results.update(_run_server(runnable, Path(states_path).resolve(), timeout_s, memory_mb, run_dir))
    return {name: results[name] for name in candidates}


def _run_server(
    candidates: dict[str, str], states_path: Path, timeout_s: float, memory_mb: int, run_dir: Path
) -> dict[str, ValidationResult]:
    job_path, results_path, log_path = run_dir / "job.json", run_dir / "results.jsonl", run_dir / "server.log"
    job = {"states_path": str(states_path), "timeout_s": timeout_s, "memory_mb": memory_mb, "candidates": candidates}
    job_path.write_text(json.dumps(job))
    # Run the entry script as a file (not -m) so the orso_warp package and its imports stay out of the
    # sandbox; -I keeps the script folder, user site and PYTHON* variables out, -B writes no bytecode.
    script = str(Path(__file__).resolve().with_name("server.py"))
    cmd = [sys.executable, "-I", "-B", script, str(job_path), str(results_path)]
    budget = 120 + len(candidates) * (timeout_s + 5)  # torch import plus every candidate's own limit
    failure = ""
    with log_path.open("w") as log:
        proc = subprocess.Popen(
            cmd, cwd=run_dir, env=_child_env(run_dir), stdin=subprocess.DEVNULL, stdout=log, stderr=log,
            start_new_session=True,
        )  # fmt: skip
        try:
            code = proc.wait(timeout=budget)
            if code != 0:
                failure = f"sandbox server exited with status {code}"
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            failure = f"sandbox server timed out after {budget:g} s"
    done: dict[str, ValidationResult] = {}
    if results_path.exists():
        for line in results_path.read_text().splitlines():
            record = json.loads(line)
            name = record.pop("name")
            done[name] = ValidationResult(**record)
    if len(done) < len(candidates):
        tail = " | ".join(line.strip() for line in log_path.read_text().strip().splitlines()[-3:])[-500:]
        reason = f"{failure or 'sandbox server stopped early'}; log {log_path}: {tail}"
        for name in candidates:
            done.setdefault(name, ValidationResult(False, reason))
    return done
