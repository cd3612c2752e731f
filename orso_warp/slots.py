"""Which env slots each arm owns during a selection step, and what happens to the worlds on a change.

A step's allocation is a number of blocks per arm. Blocks become contiguous slot ranges in arm order
(``slices``). ``single`` mode (the paper): one arm holds every slot; each arm's simulator state is
parked when another arm takes over and restored when it comes back, so every arm continues its own
trajectories. ``split`` mode: several arms share the batch; a slot that changes arm starts a new
episode (it is reset).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch
from tensordict import TensorDict

from orso_warp.env import OrsoEnv


class SlotAllocator:
    """Slot ranges per arm, ``slot_arm`` (num_envs,) on the device, and the parked states of ``single`` mode."""

    def __init__(self, env: OrsoEnv, num_arms: int, mode: Literal["single", "split"], num_blocks: int):
        self.env = env
        self.num_arms = num_arms
        self.mode = mode
        self.blocks_per_step = num_blocks if mode == "split" else 1
        """Blocks the selector hands out per step (single mode: one block, the whole batch)."""
        self.slot_arm = torch.full((env.num_envs,), -1, dtype=torch.long, device=env.device)
        """(num_envs,) arm of each slot, -1 for none."""
        self.saved_env_states: dict[int, dict[str, torch.Tensor]] = {}
        """single mode: arm -> its parked env state."""
        self.active_single: int | None = None

    def slices(self, blocks: np.ndarray) -> list[slice | None]:
        """Contiguous slot ranges in arm order for ``blocks[k]`` blocks per arm (None: no slots)."""
        block = self.env.num_envs // int(blocks.sum())
        out: list[slice | None] = [None] * self.num_arms
        start = 0
        for k in range(self.num_arms):
            if blocks[k] > 0:
                out[k] = slice(start, start + int(blocks[k]) * block)
                start = out[k].stop
        return out

    def apply(self, slices: list[slice | None], obs: TensorDict) -> TensorDict:
        """Bind the slots to their arms and bring the worlds into the state the allocation needs;
        returns the observations to act on."""
        new_slot_arm = torch.full_like(self.slot_arm, -1)
        for k, sl in enumerate(slices):
            if sl is not None:
                new_slot_arm[sl] = k
        if self.mode == "single":
            (arm,) = [k for k, sl in enumerate(slices) if sl is not None]
            obs = self._switch_single(arm, obs)
        else:
            obs = self.env.reset_worlds(new_slot_arm != self.slot_arm)  # a slot that changes arm starts anew
        self.slot_arm.copy_(new_slot_arm)
        return obs

    def _switch_single(self, arm: int, obs: TensorDict) -> TensorDict:
        """Park the current arm's worlds, bring back the chosen arm's (or fresh ones)."""
        if self.active_single == arm:
            return obs
        if self.active_single is not None:
            self.saved_env_states[self.active_single] = self.env.get_state()
        if arm in self.saved_env_states:
            self.env.set_state(self.saved_env_states.pop(arm))
            obs = self.env.get_observations()
        else:
            obs = self.env.reset_all()
        self.active_single = arm
        return obs

    def clear(self) -> TensorDict:
        """Forget every assignment and parked state (a new candidate set); every world starts anew."""
        self.saved_env_states = {}
        self.active_single = None
        self.slot_arm.fill_(-1)
        return self.env.reset_all()

    def state_dict(self) -> dict:
        cpu = lambda d: {k: v.cpu() for k, v in d.items()}  # noqa: E731
        return {"saved_env_states": {k: cpu(v) for k, v in self.saved_env_states.items()},
                "active_single": self.active_single, "slot_arm": self.slot_arm.cpu()}

    def load_state_dict(self, state: dict) -> None:
        dev = self.env.device
        self.saved_env_states = {int(k): {n: t.to(dev) for n, t in v.items()}
                                 for k, v in state["saved_env_states"].items()}
        self.active_single = state["active_single"]
        self.slot_arm.copy_(state["slot_arm"].to(dev))


__all__ = ["SlotAllocator"]
