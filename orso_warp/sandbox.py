"""Checking and running untrusted reward code (LLM or file candidates).

Two layers, because a reward candidate ends up running inside the training process:

1. ``check_source`` / ``compile_reward``: a static allow-list over the AST, then ``exec`` with a
   minimal ``__builtins__``. This is what the lead's process relies on when it calls a reward.
2. ``validate_rewards``: before a candidate is ever trained, it runs in a separate process (one
   fork per candidate from a small server that imports torch once) under rlimits, on recorded
   states, and its outputs are checked. Infinite loops, crashes and huge allocations die there.

Static policy (``check_source``):

- Imports: ``import torch``, ``import math``, ``from math import <public name>``, and
  ``from typing import Dict, Tuple, List, Optional`` (LLMs write annotations with these; the
  names are inert). Nothing else, no aliases, no star imports.
- Top level: imports, function definitions (no decorators), assignments of constant expressions
  (literals, arithmetic, names, allowed ``math.``/``torch.`` attributes; no calls), a docstring.
  ``compute_reward`` must be defined at the top level.
- Statements/expressions: an allow-list of AST node types (no class, async, generator functions,
  with, try, global/nonlocal, del, match, await/yield).
- Names: no identifier or attribute starting with ``_`` (except the throwaway ``_`` variable);
  no Python builtin outside ``SAFE_BUILTINS``; ``torch`` and ``math`` may not be rebound and may
  only appear as the root of an allowed dotted path (so ``t = torch; t.load`` cannot happen).
- ``torch.X``: only the pure tensor functions, dtypes and constants in ``TORCH_ALLOWED`` (plus
  ``torch.nn.functional.X``, ``torch.linalg.X``, ``torch.special.X`` from their own lists). File,
  process, network, serialization, RNG-state, global-config, jit/compile and cuda namespaces are
  unreachable because they are not listed. ``math.X``: any public math name.
- Attributes on other objects (tensors, dicts, ...): anything public except ``DENIED_ATTRS``
  (storage/pointer/numpy access, hooks, ``apply_``/``map_``, ``type``, ``str.format`` which can
  reach attributes through format strings, and frame/code attributes of generators).

Runtime limits (``validate_rewards``): RLIMIT_AS = the interpreter's current address space plus
``memory_mb``; RLIMIT_CPU = ``timeout_s``; RLIMIT_FSIZE = 0 (no file can grow); RLIMIT_CORE = 0;
wall timeout with SIGKILL; stdout/stderr to /dev/null; cwd a fresh folder in ``workdir``; the
environment stripped to PATH/HOME/TMPDIR/LANG and single-thread settings; the server runs as a
script (``python -I -B sandbox.py``) so the package ``__init__`` is never imported there.
"""

from __future__ import annotations

import ast
import builtins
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
import typing
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

# ---------------------------------------------------------------------------------------------
# Policy tables
# ---------------------------------------------------------------------------------------------

SAFE_BUILTINS = frozenset(
    "abs min max sum len range float int bool str enumerate zip dict list tuple set isinstance "
    "round pow divmod any all sorted reversed map filter slice frozenset iter next "
    "ValueError RuntimeError KeyError TypeError AssertionError".split()
)
"""Builtins a reward may use; every other builtin name is rejected statically and absent at run time."""

TYPING_ALLOWED = frozenset({"Dict", "Tuple", "List", "Optional"})

_TORCH_FUNCS = """
abs absolute acos arccos acosh arccosh asin arcsin asinh arcsinh atan arctan atan2 arctan2 atanh arctanh
ceil clamp clip clamp_min clamp_max cos cosh deg2rad rad2deg exp exp2 expm1 floor frac log log10 log1p
log2 logaddexp neg negative pow float_power reciprocal round rsqrt sigmoid sign sgn signbit sin sinh sqrt
square tan tanh trunc fmod remainder add sub subtract mul multiply div divide true_divide floor_divide
maximum minimum fmax fmin hypot lerp erf erfc copysign nan_to_num relu softmax log_softmax logit xlogy
heaviside addcmul addcdiv sinc
eq ne gt ge lt le greater greater_equal less less_equal not_equal isclose allclose equal isnan isinf
isfinite isneginf isposinf logical_and logical_or logical_not logical_xor where bitwise_and bitwise_or
bitwise_not bitwise_xor
sum mean prod max min amax amin aminmax argmax argmin norm std var std_mean var_mean median nanmedian
cumsum cumprod logsumexp count_nonzero nansum nanmean dist dot vdot matmul mm bmm mv einsum inner outer
cross tensordot sort argsort topk cummax cummin diff trace quantile
cat concat concatenate stack hstack vstack dstack split chunk tensor_split reshape flatten squeeze
unsqueeze transpose swapaxes permute t movedim moveaxis gather index_select masked_select narrow roll
flip fliplr flipud tile repeat_interleave broadcast_to broadcast_tensors select take_along_dim unbind
diag diagonal diag_embed tril triu atleast_1d atleast_2d
tensor as_tensor zeros ones full zeros_like ones_like full_like empty empty_like arange linspace
logspace eye scalar_tensor clone
numel is_tensor is_floating_point finfo iinfo result_type promote_types
float16 float32 float64 float double half bfloat16 int8 int16 int32 int64 long int uint8 bool
pi e inf nan Tensor Size device dtype
"""
_NN_FUNCTIONAL_FUNCS = """
relu relu6 leaky_relu elu selu celu gelu silu mish softplus softsign sigmoid tanh hardtanh hardsigmoid
logsigmoid softmax log_softmax normalize cosine_similarity pairwise_distance mse_loss l1_loss
smooth_l1_loss huber_loss pad one_hot tanhshrink
"""
_LINALG_FUNCS = "norm vector_norm matrix_norm cross vecdot det inv solve matmul diagonal"
_SPECIAL_FUNCS = "expit logit erf erfc sinc xlogy log1p expm1 exp2"

TORCH_ALLOWED = frozenset(
    [f"torch.{n}" for n in _TORCH_FUNCS.split()]
    + [f"torch.nn.functional.{n}" for n in _NN_FUNCTIONAL_FUNCS.split()]
    + [f"torch.linalg.{n}" for n in _LINALG_FUNCS.split()]
    + [f"torch.special.{n}" for n in _SPECIAL_FUNCS.split()]
    + [f"math.{n}" for n in dir(math) if not n.startswith("_")]
)
"""Every dotted path rooted at ``torch`` or ``math`` that reward code may use (random ops are
left out on purpose: a reward must not move the global RNG the policy and sim rely on)."""

MODULE_NAMES = frozenset({"torch", "math"})

DENIED_ATTRS = frozenset(
    """storage untyped_storage storage_type data_ptr const_data_ptr mutable_data_ptr numpy
    share_memory_ pin_memory record_stream module_load apply_ map_ map2_ set_ as_subclass as_strided
    as_strided_ new type backward grad_fn retain_grad reinforce format format_map mro with_traceback
    os sys builtins modules subprocess importlib globals locals""".split()
)
"""Attribute names refused on any object (tensors, dicts, strings, generators)."""

_DENIED_ATTR_PREFIXES = ("register", "gi_", "cr_", "ag_", "f_", "tb_", "co_", "func_")

_ALLOWED_NODES: tuple[type[ast.AST], ...] = (
    ast.Module, ast.FunctionDef, ast.arguments, ast.arg, ast.Return, ast.Assign, ast.AugAssign,
    ast.AnnAssign, ast.For, ast.While, ast.If, ast.Expr, ast.Pass, ast.Break, ast.Continue,
    ast.Assert, ast.Raise, ast.Import, ast.ImportFrom, ast.alias, ast.BoolOp, ast.BinOp, ast.UnaryOp,
    ast.Compare, ast.Call, ast.keyword, ast.IfExp, ast.Lambda, ast.Dict, ast.List, ast.Tuple, ast.Set,
    ast.ListComp, ast.DictComp, ast.SetComp, ast.GeneratorExp, ast.comprehension, ast.Subscript,
    ast.Slice, ast.Starred, ast.Name, ast.Attribute, ast.Constant, ast.JoinedStr, ast.FormattedValue,
    ast.NamedExpr, ast.expr_context, ast.boolop, ast.operator, ast.unaryop, ast.cmpop,
)  # fmt: skip

_CONSTANT_NODES: tuple[type[ast.AST], ...] = (
    ast.Constant, ast.UnaryOp, ast.BinOp, ast.BoolOp, ast.Compare, ast.Tuple, ast.List, ast.Set,
    ast.Dict, ast.Name, ast.Attribute, ast.expr_context, ast.operator, ast.unaryop, ast.boolop,
    ast.cmpop,
)  # fmt: skip

MAX_SOURCE_CHARS = 100_000


class UnsafeCodeError(Exception):
    """Reward source that breaks the sandbox policy (or does not parse); the message is the reason."""


# ---------------------------------------------------------------------------------------------
# Static check and in-process compile
# ---------------------------------------------------------------------------------------------


def check_source(code: str) -> None:
    """Raise ``UnsafeCodeError`` unless ``code`` follows the policy in this module's docstring."""
    if len(code) > MAX_SOURCE_CHARS:
        raise UnsafeCodeError(f"source is {len(code)} characters, the limit is {MAX_SOURCE_CHARS}")
    try:
        tree = ast.parse(code)
    except SyntaxError as e:
        raise UnsafeCodeError(f"syntax error: {e.msg} (line {e.lineno})") from None
    except (ValueError, RecursionError, MemoryError) as e:
        raise UnsafeCodeError(f"does not parse: {type(e).__name__}: {e}") from None
    _check_top_level(tree)
    try:
        _Checker().visit(tree)
    except RecursionError:
        raise UnsafeCodeError("source is nested too deeply") from None


def _fail(node: ast.AST, reason: str) -> typing.NoReturn:
    raise UnsafeCodeError(f"{reason} (line {getattr(node, 'lineno', '?')})")


def _check_top_level(tree: ast.Module) -> None:
    has_reward = False
    for i, stmt in enumerate(tree.body):
        if isinstance(stmt, ast.FunctionDef):
            has_reward |= stmt.name == "compute_reward"
        elif isinstance(stmt, (ast.Import, ast.ImportFrom)):
            pass
        elif isinstance(stmt, (ast.Assign, ast.AnnAssign)):
            if stmt.value is None or not all(isinstance(n, _CONSTANT_NODES) for n in ast.walk(stmt.value)):
                _fail(stmt, "top-level assignments must be constant expressions (no calls)")
        elif i == 0 and isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
            pass  # module docstring
        else:
            _fail(stmt, f"top-level {type(stmt).__name__} statement; only imports, defs and constants")
    if not has_reward:
        raise UnsafeCodeError("no top-level function 'compute_reward'")


def _check_identifier(node: ast.AST, name: str | None) -> None:
    if name is not None and name.startswith("_") and name != "_":
        _fail(node, f"name '{name}' starts with '_'")


def _dotted(node: ast.Attribute) -> tuple[ast.expr, list[str]]:
    """Split ``a.b.c`` into the root expression and ``["b", "c"]``."""
    attrs: list[str] = []
    cur: ast.expr = node
    while isinstance(cur, ast.Attribute):
        attrs.append(cur.attr)
        cur = cur.value
    return cur, attrs[::-1]


class _Checker(ast.NodeVisitor):
    def generic_visit(self, node: ast.AST) -> None:
        if not isinstance(node, _ALLOWED_NODES):
            _fail(node, f"{type(node).__name__} is not allowed")
        super().generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for a in node.names:
            if a.name not in MODULE_NAMES:
                _fail(node, f"import of '{a.name}'")
            if a.asname is not None:
                _fail(node, f"import alias 'as {a.asname}'")

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        allowed = {"math": {n for n in dir(math) if not n.startswith("_")}, "typing": TYPING_ALLOWED}
        if node.level or node.module not in allowed:
            _fail(node, f"import from '{node.module}'")
        for a in node.names:
            if a.name not in allowed[node.module] or a.asname is not None:
                _fail(node, f"import of '{node.module}.{a.name}'" + (f" as {a.asname}" if a.asname else ""))

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        if node.decorator_list:
            _fail(node, "decorators are not allowed")
        if any(isinstance(n, (ast.Yield, ast.YieldFrom)) for n in ast.walk(node)):
            _fail(node, "generator functions (yield) are not allowed")
        self._check_binding(node, node.name)
        self.generic_visit(node)

    def visit_arg(self, node: ast.arg) -> None:
        self._check_binding(node, node.arg)
        self.generic_visit(node)

    def visit_keyword(self, node: ast.keyword) -> None:
        _check_identifier(node, node.arg)
        self.generic_visit(node)

    def visit_Name(self, node: ast.Name) -> None:
        if isinstance(node.ctx, ast.Load):
            _check_identifier(node, node.id)
            if node.id in MODULE_NAMES:
                _fail(node, f"'{node.id}' may only be used as {node.id}.<allowed function>")
            if hasattr(builtins, node.id) and node.id not in SAFE_BUILTINS:
                _fail(node, f"builtin '{node.id}' is not allowed")
        else:
            self._check_binding(node, node.id)

    def visit_Attribute(self, node: ast.Attribute) -> None:
        root, attrs = _dotted(node)
        for a in attrs:
            _check_identifier(node, a)
        if isinstance(root, ast.Name) and root.id in MODULE_NAMES:
            path = ".".join([root.id, *attrs])
            if path not in TORCH_ALLOWED:
                _fail(node, f"'{path}' is not an allowed {root.id} function")
            if not isinstance(node.ctx, ast.Load):
                _fail(node, f"assignment to '{path}'")
            return
        for a in attrs:
            if a in DENIED_ATTRS or a.startswith(_DENIED_ATTR_PREFIXES):
                _fail(node, f"attribute '.{a}' is not allowed")
        self.visit(root)

    def _check_binding(self, node: ast.AST, name: str) -> None:
        _check_identifier(node, name)
        if name in MODULE_NAMES:
            _fail(node, f"rebinding '{name}'")
        if hasattr(builtins, name) and name not in SAFE_BUILTINS:
            _fail(node, f"binding the builtin name '{name}'")


def _restricted_import(name: str, globals=None, locals=None, fromlist=(), level=0):  # noqa: A002
    # The only import hook the reward's builtins carry; check_source already limited the names.
    modules = {"torch": torch, "math": math, "typing": typing}
    if level != 0 or name not in modules:
        raise ImportError(f"import of '{name}' is not allowed")
    return modules[name]


def compile_reward(code: str, name: str = "reward") -> Callable[[dict[str, torch.Tensor]], tuple]:
    """Check ``code``, exec it in a fresh namespace with only safe builtins, return ``compute_reward``."""
    check_source(code)
    safe = {n: getattr(builtins, n) for n in SAFE_BUILTINS if hasattr(builtins, n)}
    safe["__import__"] = _restricted_import
    namespace: dict[str, object] = {"__builtins__": safe, "__name__": f"reward_{name}", "torch": torch, "math": math}
    exec(compile(code, _filename(name), "exec"), namespace)  # noqa: S102 - checked above, that is the point
    fn = namespace.get("compute_reward")
    if not callable(fn):
        raise UnsafeCodeError("'compute_reward' is not a function")
    return fn


def _filename(name: str) -> str:
    return f"<reward {name}>"


# ---------------------------------------------------------------------------------------------
# Output checks
# ---------------------------------------------------------------------------------------------


def _same_device(a: torch.device, b: torch.device | str) -> bool:
    b = torch.device(b)
    return a.type == b.type and (a.index == b.index or a.index is None or b.index is None)


def check_step_output(reward: object, components: object, n: int, device: torch.device | str) -> str | None:
    """Return why ``(reward, components)`` is not a valid reward output for ``n`` envs, or None.

    Shape/dtype/device checks are host-only; finiteness costs one device sync in total (one stacked
    flag tensor), and a slow per-tensor search runs only when something is already wrong.
    """
    if not isinstance(reward, torch.Tensor):
        return f"reward is {type(reward).__name__}, expected torch.Tensor"
    if tuple(reward.shape) != (n,):
        return f"reward has shape {tuple(reward.shape)}, expected ({n},)"
    if not reward.is_floating_point():
        return f"reward has dtype {reward.dtype}, expected a floating dtype"
    if not _same_device(reward.device, device):
        return f"reward is on {reward.device}, expected {device}"
    if not isinstance(components, dict):
        return f"components is {type(components).__name__}, expected dict[str, torch.Tensor]"
    for key, value in components.items():
        if not isinstance(key, str):
            return f"component key {key!r} is {type(key).__name__}, expected str"
        if not isinstance(value, torch.Tensor):
            return f"component '{key}' is {type(value).__name__}, expected torch.Tensor"
        if tuple(value.shape) != (n,):
            return f"component '{key}' has shape {tuple(value.shape)}, expected ({n},)"
        if not _same_device(value.device, device):
            return f"component '{key}' is on {value.device}, expected {device}"
    named = [("reward", reward)] + [(f"component '{k}'", v) for k, v in components.items() if v.is_floating_point()]
    if bool(torch.stack([torch.isfinite(v).all() for _, v in named]).all()):
        return None
    for label, value in named:
        if bool(torch.isnan(value).any()):
            return f"{label} has NaN"
        if bool(torch.isinf(value).any()):
            return f"{label} has Inf"
    return None


def _check_return(out: object, n: int, device: torch.device) -> str | None:
    if not isinstance(out, tuple) or len(out) != 2:
        what = f"a {len(out)}-tuple" if isinstance(out, tuple) else type(out).__name__
        return f"returned {what}, expected a 2-tuple (reward, components)"
    return check_step_output(out[0], out[1], n, device)


def _batch(state: dict[str, torch.Tensor]) -> tuple[int, torch.device]:
    """Env count and device of a recorded state (``actions`` is documented for every task)."""
    ref = state.get("actions")
    if ref is None:
        dims = [v.shape[0] for v in state.values() if isinstance(v, torch.Tensor) and v.dim() > 0]
        ref_n = max(set(dims), key=dims.count)
        ref = next(v for v in state.values() if isinstance(v, torch.Tensor) and v.dim() > 0 and v.shape[0] == ref_n)
    return ref.shape[0], ref.device


# ---------------------------------------------------------------------------------------------
# Evaluation on recorded states
# ---------------------------------------------------------------------------------------------


@dataclass
class ValidationResult:
    """Outcome of running one candidate on the recorded states."""

    ok: bool
    """True when every recorded step produced a valid, finite output."""
    reason: str = ""
    """Why the candidate was rejected (empty when ok)."""
    component_names: list[str] = field(default_factory=list)
    """Component keys the candidate returns."""
    reward_mean: float = math.nan
    """Mean total reward over all recorded steps and envs."""
    reward_min: float = math.nan
    reward_max: float = math.nan
    elapsed_s: float = 0.0
    """Wall time of the evaluation (compile plus all steps)."""


def _describe_exception(e: BaseException, name: str, code: str) -> str:
    msg = str(e).strip().splitlines()[0][:300] if str(e).strip() else ""
    if isinstance(e, MemoryError) or "can't allocate memory" in msg or "out of memory" in msg.lower():
        return f"memory limit: {type(e).__name__}" + (f": {msg}" if msg else "")
    where = ""
    frames = [f for f in traceback.extract_tb(e.__traceback__) if f.filename == _filename(name)]
    if frames and frames[-1].lineno:
        lines = code.splitlines()
        line = lines[frames[-1].lineno - 1].strip() if frames[-1].lineno <= len(lines) else ""
        where = f" (line {frames[-1].lineno}: {line[:120]})"
    return f"raised {type(e).__name__}: {msg}{where}"


def _unchanged(a: object, b: object) -> bool:
    if not isinstance(a, torch.Tensor) or not isinstance(b, torch.Tensor):
        return a == b
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.is_floating_point():
        return bool(((a == b) | (torch.isnan(a) & torch.isnan(b))).all())
    return bool(torch.equal(a, b))


def evaluate_reward(code: str, name: str, states: list[dict[str, torch.Tensor]]) -> ValidationResult:
    """Compile and run a candidate on every recorded state in this process (call it in a sandbox)."""
    start = time.perf_counter()

    def fail(reason: str) -> ValidationResult:
        return ValidationResult(False, reason, elapsed_s=time.perf_counter() - start)

    try:
        fn = compile_reward(code, name)
    except UnsafeCodeError as e:
        return fail(f"unsafe: {e}")
    except BaseException as e:  # a constant expression can still raise or blow up at exec time
        return fail(_describe_exception(e, name, code))
    names: list[str] | None = None
    total, count, lo, hi = 0.0, 0, math.inf, -math.inf
    for step, state in enumerate(states):
        n, device = _batch(state)
        snapshot = {k: v.clone() if isinstance(v, torch.Tensor) else v for k, v in state.items()}
        arg = dict(state)
        try:
            out = fn(arg)
        except BaseException as e:
            return fail(f"{_describe_exception(e, name, code)} at recorded step {step}")
        reason = _check_return(out, n, device)
        if reason is not None:
            return fail(f"{reason} (recorded step {step})")
        if set(arg) != set(state) or any(arg[k] is not state[k] for k in state):
            return fail("modified the state dict (reward code must not write to its inputs)")
        for k, v in snapshot.items():
            if not _unchanged(state[k], v):
                return fail(f"modified state['{k}'] in place (reward code must not write to its inputs)")
        reward, components = out
        keys = list(components)
        if names is None:
            names = keys
        elif keys != names:
            return fail(f"component names changed between steps: {names} then {keys}")
        r = reward.detach().double()
        total, count = total + float(r.sum()), count + r.numel()
        lo, hi = min(lo, float(r.min())), max(hi, float(r.max()))
    if count == 0:
        return fail("no recorded states to evaluate on")
    return ValidationResult(True, "", names or [], total / count, lo, hi, time.perf_counter() - start)


# ---------------------------------------------------------------------------------------------
# Process isolation
# ---------------------------------------------------------------------------------------------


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


def _serve(job_path: Path, results_path: Path) -> None:
    """Sandbox server: load the states once, then evaluate each candidate in its own fork."""
    job = json.loads(job_path.read_text())
    torch.set_num_threads(1)  # before any fork: no OpenMP pool to inherit in a broken state
    states = torch.load(job["states_path"], map_location="cpu", weights_only=True)  # no CUDA before fork
    for name, code in job["candidates"].items():
        target = functools.partial(evaluate_reward, code, name, states)
        result = run_limited(target, job["timeout_s"], job["memory_mb"])
        with results_path.open("a") as f:  # one line per candidate as it finishes
            f.write(json.dumps({"name": name, **asdict(result)}) + "\n")


def _child_env(home: Path) -> dict[str, str]:
    return {
        "PATH": "/usr/bin:/bin",
        "HOME": str(home),
        "TMPDIR": str(home),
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
    ``memory_mb`` apply to each candidate. ``workdir`` receives a fresh ``validate-*`` run folder
    (job, results and the server's log); default: the system temp dir.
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
    # Run this file as a script (not -m) so the package __init__ and its imports stay out of the
    # sandbox; -I keeps the script folder, user site and PYTHON* variables out, -B writes no bytecode.
    script = str(Path(__file__).resolve())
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


if __name__ == "__main__":
    _serve(Path(sys.argv[1]), Path(sys.argv[2]))
