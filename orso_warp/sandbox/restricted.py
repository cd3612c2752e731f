"""Restricted compilation: a checked source exec'd in a fresh namespace with only safe builtins."""

from __future__ import annotations

import builtins
import math
import types
import typing
from collections.abc import Callable

import torch

from .checker import SAFE_BUILTINS, UnsafeCodeError, check_source

_CONSTANT_TYPES = (type(None), bool, int, float, complex, str, bytes, torch.dtype)


def _restricted_import(name: str, globals=None, locals=None, fromlist=(), level=0):  # noqa: A002
    # The only import hook the reward's builtins carry; check_source already limited the names.
    modules = {"torch": torch, "math": math, "typing": typing}
    if level != 0 or name not in modules:
        raise ImportError(f"import of '{name}' is not allowed")
    return modules[name]


def filename(name: str) -> str:
    """The code object's file name of candidate ``name`` (tracebacks are matched against it)."""
    return f"<reward {name}>"


def _is_constant(value: object) -> bool:
    if isinstance(value, tuple):
        return all(_is_constant(v) for v in value)
    return isinstance(value, _CONSTANT_TYPES)


def _check_namespace(namespace: dict[str, object], name: str) -> None:
    """After exec: every module-level object is an import, a function of this code or an immutable
    constant (the static rules already say so; this checks what the exec actually produced)."""
    own = filename(name)
    for key, value in namespace.items():
        if key.startswith("__"):
            continue
        if value is torch or value is math or value is typing:
            continue
        if isinstance(value, types.FunctionType) and value.__code__.co_filename == own:
            continue
        if isinstance(value, types.BuiltinFunctionType) and getattr(value, "__module__", None) == "math":
            continue  # from math import sqrt
        if key in typing.__all__ and value is getattr(typing, key, None):
            continue  # from typing import Dict
        if not _is_constant(value):
            raise UnsafeCodeError(f"module-level '{key}' is a {type(value).__name__}, not an immutable constant")


def compile_reward(code: str, name: str = "reward") -> Callable[[dict[str, torch.Tensor]], tuple]:
    """Check ``code``, exec it in a fresh namespace with only safe builtins, return ``compute_reward``."""
    check_source(code)
    safe = {n: getattr(builtins, n) for n in SAFE_BUILTINS if hasattr(builtins, n)}
    safe["__import__"] = _restricted_import
    namespace: dict[str, object] = {"__builtins__": safe, "__name__": f"reward_{name}", "torch": torch, "math": math}
    exec(compile(code, filename(name), "exec"), namespace)  # noqa: S102 - checked above, that is the point
    _check_namespace(namespace, name)
    fn = namespace.get("compute_reward")
    if not isinstance(fn, types.FunctionType):
        raise UnsafeCodeError("'compute_reward' is not a function")
    return fn
