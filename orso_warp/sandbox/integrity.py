"""Integrity of what reward code can reach: torch's, the tensor class's and math's method tables.

The static check forbids every attribute assignment, so a reward cannot patch ``torch.Tensor.sum``
or ``torch.mean``; this is the runtime check behind it (a checker bug, or code that is not checked).
A baseline is taken when this module is imported, before any candidate is compiled: the public
names of ``torch``, ``torch.nn.functional``, ``torch.linalg``, ``torch.special``, ``math`` and
``builtins`` (identity of each value), every attribute of ``torch.Tensor`` (the one mutable class a
reward reaches), and the code and defaults of the Python functions among them.

``tensor_class_tampered`` (a few us) runs after every eager reward call, so the offender is known;
``check`` (~1 ms) runs before and after validation and once per selection step. ``restore``
puts the baseline back; what it cannot put back is returned (then stop the run).
Names that appear on a module later (a submodule imported lazily) are not tampering; names that
appear on ``torch.Tensor`` are (an added attribute can shadow a method of its base class).
"""

from __future__ import annotations

import builtins
import copyreg
import math
import operator
import types

import torch

# torch._dynamo rebinds torch.manual_seed when it is first imported (tensordict and rsl-rl import it): imported
# here, before the baseline, so that whichever of them loads later does not look like tampering.
import torch._dynamo  # noqa: F401
import torch.linalg
import torch.nn.functional
import torch.special

_MODULES: tuple[types.ModuleType, ...] = (torch, torch.nn.functional, torch.linalg, torch.special, math, builtins)
_CLASSES: tuple[type, ...] = (torch.Tensor,)


class TamperError(RuntimeError):
    """Reward code changed a method table it can reach (the change has been undone)."""


def _function_parts(value: object) -> tuple | None:
    if isinstance(value, types.FunctionType):
        return (value.__code__, value.__defaults__, value.__kwdefaults__)
    return None


def _same(fn: types.FunctionType, parts: tuple) -> bool:
    return all(a is b for a, b in zip(_function_parts(fn) or (), parts))


class Baseline:
    """The method tables as they were at import (references to the objects, so ids cannot be reused)."""

    def __init__(self) -> None:
        copyreg._slotnames(torch.Tensor)  # the cache copy/pickle would add to the class later: add it now
        self.modules = {m: {k: v for k, v in vars(m).items() if not k.startswith("_")} for m in _MODULES}
        self.classes = {c: dict(vars(c)) for c in _CLASSES}
        self._tensor_values = tuple(self.classes[torch.Tensor].values())
        self.functions = {
            f"{_owner_name(owner)}.{k}": (v, parts)
            for owner, table in [*self.modules.items(), *self.classes.items()]
            for k, v in table.items()
            if (parts := _function_parts(v)) is not None
        }
        """Python functions among them: name -> (function, (code, defaults, kwdefaults))."""

    def tensor_class_tampered(self) -> list[str]:
        """Names of ``torch.Tensor`` that were set, replaced or deleted (cheap: run after each call)."""
        current, base = vars(torch.Tensor), self.classes[torch.Tensor]
        # Fast path (~4 us): same length, same objects in the same order (replacing a value keeps its place).
        if len(current) == len(base) and all(map(operator.is_, current.values(), self._tensor_values)):
            return []
        changed = {k for k in base if current.get(k, _MISSING) is not base[k]} | (set(current) - set(base))
        return [f"torch.Tensor.{k}" for k in sorted(changed)]

    def check(self) -> list[str]:
        """Every tampered name (module attributes, tensor-class attributes, function code/defaults)."""
        bad = self.tensor_class_tampered()
        for m, base in self.modules.items():
            current = vars(m)
            bad += [f"{m.__name__}.{k}" for k, v in base.items() if current.get(k, _MISSING) is not v]
        bad += [f"{name} (code or defaults)" for name, (fn, parts) in self.functions.items() if not _same(fn, parts)]
        return bad

    def restore(self) -> list[str]:
        """Put the baseline back; returns what could not be restored (empty: all is as at import)."""
        failed: list[str] = []

        def attempt(name: str, action, *args) -> None:
            try:
                action(*args)
            except Exception:
                failed.append(name)

        for c, base in self.classes.items():
            for k in [k for k in vars(c) if k not in base]:
                attempt(f"torch.Tensor.{k}", delattr, c, k)
            for k, v in base.items():
                if vars(c).get(k, _MISSING) is not v:
                    attempt(f"torch.Tensor.{k}", setattr, c, k, v)
        for m, base in self.modules.items():
            for k, v in base.items():
                if vars(m).get(k, _MISSING) is not v:
                    attempt(f"{m.__name__}.{k}", setattr, m, k, v)
        for name, (fn, parts) in self.functions.items():
            if not _same(fn, parts):
                attempt(name, _set_function, fn, *parts)
        if not failed:  # a value put back can sit elsewhere in the class dict's order: refresh the fast path
            self._tensor_values = tuple(vars(torch.Tensor).values())
        return failed


_MISSING = object()


def _owner_name(owner: object) -> str:
    return f"torch.{owner.__name__}" if isinstance(owner, type) else owner.__name__


def _set_function(fn: types.FunctionType, code, defaults, kwdefaults) -> None:
    fn.__code__, fn.__defaults__, fn.__kwdefaults__ = code, defaults, kwdefaults


BASELINE = Baseline()
"""Taken at import of the sandbox package, before any reward code has run in this process."""


def check() -> list[str]:
    """Tampered names since import (empty when intact). ~1 ms: once per selection step."""
    return BASELINE.check()


def restore() -> list[str]:
    """Undo any tampering; returns the names that could not be restored."""
    return BASELINE.restore()


def check_and_restore() -> tuple[list[str], list[str]]:
    """``(tampered, not restored)``: check, and restore when something was tampered with."""
    bad = check()
    return bad, (restore() if bad else [])
