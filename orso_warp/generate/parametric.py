"""Parametric reward candidates: known shaping terms with weights drawn over plausible ranges.

The no-LLM generator the ORSO authors propose in their review answer. A *block* is one reward term
(a code template plus log-uniform ranges for its parameters); it applies to a task when every
reward-state name it reads is in ``task.reward_state_doc``. Blocks of one *group* are alternative
forms of the same idea (linear vs exp-shaped upright bonus), so a candidate holds at most one per
group. ``resample_around`` is the iterative-improvement step: it perturbs good candidates in log space.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from orso_warp.generate import Candidate


@dataclass(frozen=True)
class Block:
    """One reward term. ``expr`` is a Python expression with ``{param}`` placeholders."""

    name: str
    """Component name in the reward's dict (unique over all blocks)."""
    expr: str
    """Expression of ``state`` producing an (N,) tensor, e.g. '{weight} * state["progress"]'."""
    requires: tuple[str, ...]
    """Reward-state names the expression reads."""
    params: tuple[tuple[str, float, float], ...] = (("weight", 0.1, 1.0),)
    """(name, low, high): a log-uniform range of a positive parameter."""


@dataclass(frozen=True)
class Group:
    """Alternative forms of one shaping idea; a candidate includes one of them with ``p_include``."""

    name: str
    p_include: float
    """Chance a sampled candidate has this group (1.0: always, when it applies)."""
    blocks: tuple[Block, ...]
    goal: bool = False
    """Drives the task itself (progress, pole upright); every candidate keeps at least one goal group."""


def _temp_block(name: str, expr: str, requires: tuple[str, ...], w: tuple[float, float], t: tuple[float, float]):
    return Block(name, expr, requires, (("weight", *w), ("temperature", *t)))


GROUPS: tuple[Group, ...] = (
    # --- locomotion (ant, humanoid) ---
    Group("drive", 1.0, (
        Block("progress", '{weight} * state["progress"]', ("progress",), (("weight", 0.5, 2.0),)),
        Block("forward_velocity", '{weight} * state["torso_velocity"][:, 0]', ("torso_velocity",),
              (("weight", 0.5, 2.0),)),
    ), goal=True),
    Group("upright", 0.6, (
        Block("upright", '{weight} * state["up_proj"]', ("up_proj",), (("weight", 0.05, 1.0),)),
        _temp_block("upright_exp", '{weight} * torch.exp((state["up_proj"] - 1.0) / {temperature})', ("up_proj",),
                    (0.05, 1.0), (0.05, 1.0)),
    )),
    Group("heading", 0.5, (
        Block("heading", '{weight} * state["heading_proj"]', ("heading_proj",), (("weight", 0.05, 1.0),)),
        _temp_block("heading_exp", '{weight} * torch.exp((state["heading_proj"] - 1.0) / {temperature})',
                    ("heading_proj",), (0.05, 1.0), (0.05, 1.0)),
    )),
    Group("energy", 0.5, (
        Block("energy", '-{weight} * torch.sum(torch.abs(state["actions"] * state["dof_vel"]), dim=-1)',
              ("actions", "dof_vel"), (("weight", 1e-4, 0.05),)),
    )),
    Group("joint_limit", 0.4, (
        Block("joint_limit", '-{weight} * (torch.abs(state["dof_pos_scaled"]) > 0.99).float().sum(dim=-1)',
              ("dof_pos_scaled",), (("weight", 0.01, 1.0),)),
    )),
    Group("spin", 0.2, (
        Block("spin_cost", '-{weight} * torch.sum(state["torso_ang_velocity"] ** 2, dim=-1)',
              ("torso_ang_velocity",), (("weight", 1e-3, 0.1),)),
    )),
    # --- cartpole ---
    Group("pole", 1.0, (
        Block("pole_upright", '{weight} * (1.0 - state["pole_angle"] ** 2)', ("pole_angle",),
              (("weight", 0.5, 2.0),)),
        _temp_block("pole_upright_exp", '{weight} * torch.exp(-state["pole_angle"] ** 2 / {temperature})',
                    ("pole_angle",), (0.5, 2.0), (0.01, 1.0)),
    ), goal=True),
    Group("cart_position", 0.5, (
        Block("cart_position", '-{weight} * state["cart_pos"] ** 2', ("cart_pos",), (("weight", 0.01, 1.0),)),
    )),
    Group("cart_velocity", 0.5, (
        Block("cart_velocity", '-{weight} * torch.abs(state["cart_vel"])', ("cart_vel",), (("weight", 1e-3, 0.1),)),
    )),
    Group("pole_velocity", 0.5, (
        Block("pole_velocity", '-{weight} * torch.abs(state["pole_angvel"])', ("pole_angvel",),
              (("weight", 1e-3, 0.1),)),
    )),
    # --- every task ---
    Group("alive", 0.7, (
        Block("alive", '{weight} * (~state["terminated"]).float()', ("terminated",), (("weight", 0.05, 2.0),)),
    )),
    Group("termination", 0.4, (
        Block("termination", '-{weight} * state["terminated"].float()', ("terminated",), (("weight", 0.1, 5.0),)),
    )),
    Group("action_cost", 0.6, (
        Block("action_cost", '-{weight} * torch.sum(state["actions"] ** 2, dim=-1)', ("actions",),
              (("weight", 1e-3, 0.1),)),
    )),
    Group("metric", 0.1, (
        Block("task_metric", '{weight} * state["task_metric"]', ("task_metric",), (("weight", 0.5, 2.0),)),
    )),
)  # fmt: skip

BLOCKS: dict[str, tuple[Group, Block]] = {b.name: (g, b) for g in GROUPS for b in g.blocks}

PARAM_SPREAD = 10.0
"""``resample_around`` may move a parameter this factor beyond its sampling range, no further."""


def _round(value: float) -> float:
    return float(f"{value:.4g}")  # the value the rendered code holds, so params and code agree


def _blocks_of(params: dict[str, float]) -> list[str]:
    return list(dict.fromkeys(key.split(".", 1)[0] for key in params))


def render(name: str, params: dict[str, float], header: str = "") -> str:
    """Source of a candidate holding the blocks named in ``params`` (``"block.param" -> value``)."""
    blocks = _blocks_of(params)
    lines = [f"# Parametric reward candidate {name} (orso_warp.generate.parametric){header}"]
    lines += [f"# blocks: {', '.join(blocks)}"] + [f"#   {k} = {v:.4g}" for k, v in params.items()]
    lines += [
        "import torch",
        "",
        "",
        "def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:",
    ]
    for block_name in blocks:
        block = BLOCKS[block_name][1]
        values = {p: f"{params[f'{block_name}.{p}']:.4g}" for p, _, _ in block.params}
        lines.append(f"    {block_name} = {block.expr.format(**values)}")
    lines.append(f"    reward = {' + '.join(blocks)}")
    lines += ["    components = {"] + [f'        "{b}": {b},' for b in blocks] + ["    }"]
    lines.append("    return reward, components")
    return "\n".join(lines) + "\n"


class ParametricGenerator:
    """Seeded sampler of parametric candidates for one task (same seed, same calls: same candidates)."""

    def __init__(self, task: object, seed: int = 0, p_toggle: float = 0.25) -> None:
        self.task = task
        self.seed = seed
        self.p_toggle = p_toggle
        """Chance ``resample_around`` adds or drops one group of a parent."""
        self.rng = random.Random(seed)
        available = set(task.reward_state_doc)
        self.groups = [g for g in GROUPS if any(set(b.requires) <= available for b in g.blocks)]
        self.blocks = {g.name: [b for b in g.blocks if set(b.requires) <= available] for g in self.groups}
        if not self.groups:
            raise ValueError(
                f"no parametric block applies to task {task.name!r}: its reward state has {sorted(available)}"
            )
        self.count = 0

    def _draw(self, block: Block) -> dict[str, float]:
        return {
            f"{block.name}.{p}": _round(math.exp(self.rng.uniform(math.log(lo), math.log(hi))))
            for p, lo, hi in block.params
        }

    def _candidate(self, params: dict[str, float]) -> Candidate:
        name = f"{self.task.name}_p{self.count:03d}"
        self.count += 1
        return Candidate(name, render(name, params, f", seed {self.seed}"), params, "parametric")

    def _fix_goal(self, chosen: dict[str, Block]) -> None:
        """Keep at least one goal group (and at least one block) in a candidate."""
        goals = [g for g in self.groups if g.goal]
        if goals and not any(g.goal for g in self.groups if g.name in chosen):
            g = self.rng.choice(goals)
            chosen[g.name] = self.rng.choice(self.blocks[g.name])
        if not chosen:
            g = self.rng.choice(self.groups)
            chosen[g.name] = self.rng.choice(self.blocks[g.name])

    def sample(self, k: int) -> list[Candidate]:
        """``k`` fresh candidates: each group included with its probability, a random form, log-uniform params."""
        out = []
        for _ in range(k):
            chosen = {
                g.name: self.rng.choice(self.blocks[g.name]) for g in self.groups if self.rng.random() < g.p_include
            }
            self._fix_goal(chosen)
            params: dict[str, float] = {}
            for g in self.groups:  # a fixed group order keeps the rendered code stable
                if g.name in chosen:
                    params |= self._draw(chosen[g.name])
            out.append(self._candidate(params))
        return out

    def resample_around(self, best: list[Candidate], k: int, scale: float = 0.3) -> list[Candidate]:
        """``k`` children of ``best`` (round robin): params times exp(scale * N(0, 1)), sometimes a group toggled."""
        if not best:
            raise ValueError("resample_around needs at least one parent")
        for c in best:
            unknown = [b for b in _blocks_of(c.params) if b not in BLOCKS]
            if c.origin != "parametric" or unknown:
                raise ValueError(f"candidate {c.name!r} is not parametric ({c.origin}, unknown blocks {unknown})")
        out = []
        for i in range(k):
            parent = best[i % len(best)]
            chosen = {BLOCKS[b][0].name: BLOCKS[b][1] for b in _blocks_of(parent.params)}
            params = {}
            for key, value in parent.params.items():
                block, p = key.split(".", 1)
                _, lo, hi = next(spec for spec in BLOCKS[block][1].params if spec[0] == p)
                moved = value * math.exp(scale * self.rng.gauss(0.0, 1.0))
                params[key] = _round(min(max(moved, lo / PARAM_SPREAD), hi * PARAM_SPREAD))
            if self.rng.random() < self.p_toggle:
                g = self.rng.choice(self.groups)
                if g.name in chosen:
                    del chosen[g.name]
                else:
                    chosen[g.name] = self.rng.choice(self.blocks[g.name])
                self._fix_goal(chosen)
            merged: dict[str, float] = {}
            for g in self.groups:
                if g.name in chosen:
                    block = chosen[g.name]
                    kept = {key: v for key, v in params.items() if key.split(".", 1)[0] == block.name}
                    merged |= kept or self._draw(block)
            out.append(self._candidate(merged))
        return out
