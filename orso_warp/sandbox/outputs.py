"""Output checks: the contract a reward's return value meets on every call, and bounded reasons.

``output_problem`` is the host-only part (types, shapes, dtypes, devices, component names: no device
sync), run on every call. ``check_step_output`` adds finiteness with one sync (validation). In training
finiteness is a device-side flag (``candidates.GuardedReward``), read once per PPO iteration.
"""

from __future__ import annotations

import re

import torch

MAX_REASON_CHARS = 2000
"""Longest reason kept (validation results, quarantine reasons, logs, history rows)."""

MAX_COMPONENTS = 32
"""Most reward components a candidate may return (each one is a TensorBoard series and a history column)."""

COMPONENT_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\- ]{0,63}")
"""A component name: 1-64 letters, digits, '_', '.', '-', spaces (no '/': it nests TensorBoard tags)."""

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]+")


def short_reason(text: object, limit: int = MAX_REASON_CHARS) -> str:
    """``text`` as one printable line of at most ``limit`` characters (a reason may come from reward code)."""
    s = text if isinstance(text, str) else str(text)
    total = len(s)
    s = _CONTROL.sub(" ", s[: 2 * limit]).strip()
    if len(s) <= limit and total <= 2 * limit:
        return s
    head = s[: limit - 32]  # the marker below is at most 32 characters
    return f"{head} ... [{total - len(head)} more]"


def same_device(a: torch.device, b: torch.device | str) -> bool:
    if a == b:
        return True
    b = torch.device(b)
    return a.type == b.type and (a.index == b.index or a.index is None or b.index is None)


def check_component_names(names: list[str]) -> str | None:
    """Why a candidate's component names are not acceptable, or None."""
    if len(names) > MAX_COMPONENTS:
        return f"{len(names)} components, the limit is {MAX_COMPONENTS}"
    for key in names:
        if not COMPONENT_NAME.fullmatch(key):
            return f"component name {short_reason(repr(key), 80)} is not 1-64 of [A-Za-z0-9_.- ]"
    return None


def _tensor_problem(label: str, value: object, n: int, device: torch.device | str, floating: bool) -> str | None:
    if not isinstance(value, torch.Tensor):
        return f"{label} is {type(value).__name__}, expected torch.Tensor"
    if tuple(value.shape) != (n,):
        return f"{label} has shape {tuple(value.shape)}, expected ({n},)"
    if floating and not value.is_floating_point():
        return f"{label} has dtype {value.dtype}, expected a floating dtype"
    if value.is_complex():
        return f"{label} has dtype {value.dtype}, expected a real dtype"
    if not same_device(value.device, device):
        return f"{label} is on {value.device}, expected {device}"
    return None


def output_problem(
    reward: object, components: object, n: int, device: torch.device | str, names: list[str] | None = None
) -> str | None:
    """Why ``(reward, components)`` breaks the contract for ``n`` envs, or None. Host-only (no sync).

    ``names``: the component names fixed at validation, in order (None: any names that pass
    ``check_component_names``).
    """
    problem = _tensor_problem("reward", reward, n, device, floating=True)
    if problem is not None:
        return problem
    if not isinstance(components, dict):
        return f"components is {type(components).__name__}, expected dict[str, torch.Tensor]"
    for key, value in components.items():
        if not isinstance(key, str):
            return f"component key {short_reason(repr(key), 80)} is {type(key).__name__}, expected str"
        problem = _tensor_problem(f"component '{key}'", value, n, device, floating=False)
        if problem is not None:
            return problem
    keys = list(components)
    if names is not None and keys != names:
        return f"component names {short_reason(keys, 300)} differ from {short_reason(names, 300)} (fixed at validation)"
    return check_component_names(keys)


def return_problem(out: object, n: int, device: torch.device | str, names: list[str] | None = None) -> str | None:
    """``output_problem`` of a call's whole return value (first: is it a ``(reward, components)`` pair)."""
    if not isinstance(out, tuple) or len(out) != 2:
        what = f"a {len(out)}-tuple" if isinstance(out, tuple) else type(out).__name__
        return f"returned {what}, expected a 2-tuple (reward, components)"
    return output_problem(out[0], out[1], n, device, names)


def check_step_output(
    reward: object, components: object, n: int, device: torch.device | str, names: list[str] | None = None
) -> str | None:
    """Return why ``(reward, components)`` is not a valid reward output for ``n`` envs, or None.

    The host checks of ``output_problem``; finiteness costs one device sync in total (one stacked
    flag tensor), and a slow per-tensor search runs only when something is already wrong.
    """
    problem = output_problem(reward, components, n, device, names)
    if problem is not None:
        return problem
    assert isinstance(reward, torch.Tensor) and isinstance(components, dict)
    named = [("reward", reward)] + [(f"component '{k}'", v) for k, v in components.items() if v.is_floating_point()]
    if bool(torch.stack([torch.isfinite(v).all() for _, v in named]).all()):
        return None
    for label, value in named:
        if bool(torch.isnan(value).any()):
            return f"{label} has NaN"
        if bool(torch.isinf(value).any()):
            return f"{label} has Inf"
    return None
