"""The arm bank: K independent PPO learners that share one batched simulator.

Arm k (one per reward candidate) acts on a contiguous block of env slots, ``slices[k]``, or on
none. The ORSO loop only talks to this interface, so a batched implementation
(``orso_warp.batched_bank``) can replace the stock rsl-rl learners (``StockArmBank``) without
touching the loop or the selectors.

One PPO iteration, exactly as rsl-rl's runner does it::

    bank.set_allocation(slices)                 # between selection steps only
    with torch.inference_mode():
        for _ in range(num_steps_per_env):
            actions = bank.act(obs)              # (num_envs, num_actions)
            obs, rew, dones, extras = env.step(actions)
            bank.process_env_step(obs, rew, dones, extras)
        bank.compute_returns(obs)
    losses = bank.update()                      # {arm: {"value": .., "surrogate": .., ...}}
"""

from __future__ import annotations

import contextlib
import io
from abc import ABC, abstractmethod
from collections.abc import Iterator
from types import SimpleNamespace

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from orso_warp import distributed
from orso_warp.config import PPOConfig  # noqa: F401  (defined beside OrsoConfig; imported from here too)


class ArmBank(ABC):
    """K PPO learners on slot blocks of one env batch. ``slices[k]`` is arm k's block or None."""

    num_arms: int
    num_envs: int
    num_actions: int
    slices: list[slice | None]

    @abstractmethod
    def set_allocation(self, slices: list[slice | None]) -> None:
        """Give arm k the env slots ``slices[k]`` (None: no slots). Called between PPO iterations."""

    @abstractmethod
    def act(self, obs: TensorDict) -> torch.Tensor:
        """Sample actions (num_envs, num_actions) for every slot from the arm that owns it."""

    @abstractmethod
    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        """Record one env step (rewards (num_envs,), dones (num_envs,)) for the arms with slots."""

    @abstractmethod
    def compute_returns(self, obs: TensorDict) -> None:
        """Bootstrap and compute GAE returns for the arms with slots."""

    @abstractmethod
    def update(self) -> dict[int, dict[str, float]]:
        """One PPO update of every arm with slots; returns per-arm mean losses, learning rate and mean action
        std in the update's last minibatch (``policy_std``, rsl-rl's Model/mean_policy_std: a collapsing
        exploration noise shows there)."""

    def start_update(self) -> None:
        """``update`` with its numbers left on the device for ``update_stats`` to read: the loop launches
        the next rollout in between (``host_copy.py``). Here (the stock learners) the update reads them at
        once; the batched bank overrides both."""
        self._pending_stats = self.update()

    def update_stats(self) -> dict[int, dict[str, float]]:
        """What the ``update`` of the last ``start_update`` returns."""
        return self._pending_stats

    @abstractmethod
    def act_inference(self, obs: TensorDict, arm: int) -> torch.Tensor:
        """Deterministic actions of arm ``arm`` for all rows of ``obs``."""

    @abstractmethod
    def arm_state_dict(self, arm: int) -> dict:
        """rsl-rl checkpoint dict of one arm: actor/critic/optimizer state dicts (+ learning rate)."""

    @abstractmethod
    def load_arm_state_dict(self, arm: int, state: dict) -> None:
        """Inverse of ``arm_state_dict``."""

    @abstractmethod
    def reset_arm(self, arm: int) -> None:
        """Replace arm ``arm``'s learner by a fresh one, as a new bank would build it: new random
        actor/critic weights, empty optimizer state (step count 0), fresh observation normaliser, the
        configured learning rate. Used when a new candidate set replaces the arms (``rounds.py``)."""

    def active_arms(self) -> list[int]:
        return [k for k, s in enumerate(self.slices) if s is not None]


@contextlib.contextmanager
def matmul_precision(precision: str, device: torch.device | str) -> Iterator[None]:
    """CUDA fp32 matmuls inside the block in TF32 (``"tf32"``, and ``"bf16"``'s fp32 layers) or full fp32
    (``"fp32"``), restored after.

    Scoped to the learners' calls so the physics, the rewards and the user's own code keep the process
    setting; CPU devices are left alone. A CUDA graph keeps the kernels chosen at its capture, so a
    graphed call needs the setting only then. ``set_float32_matmul_precision`` rather than the
    ``fp32_precision`` attributes: it keeps torch's legacy ``allow_tf32`` flag readable for other code.
    """
    if torch.device(device).type != "cuda":
        yield
        return
    old = torch.get_float32_matmul_precision()
    torch.set_float32_matmul_precision("highest" if precision == "fp32" else "high")
    try:
        yield
    finally:
        torch.set_float32_matmul_precision(old)


def _quiet(fn, *args, **kwargs):
    """rsl-rl prints each model it builds; K arms would flood the console."""
    with contextlib.redirect_stdout(io.StringIO()):
        return fn(*args, **kwargs)


class StockArmBank(ArmBank):
    """The reference bank: one unmodified rsl-rl ``PPO`` per arm, each stepping its own slot slice.

    Correct and simple, but every learner is launch-bound, so K learners cost ~K times one.
    """

    def __init__(self, num_arms: int, obs: TensorDict, num_actions: int, cfg: PPOConfig, device: str | torch.device,
                 *, precision: str = "fp32"):
        self.num_arms = num_arms
        self.precision = precision
        self.num_envs = obs.batch_size[0]
        self.num_actions = num_actions
        self.cfg = cfg
        self.device = str(device)
        self._obs_template = obs[:1].clone()
        self.learners: list[PPO] = [self._new_learner(obs) for _ in range(num_arms)]
        self.slices = [None] * num_arms
        self._actions = torch.zeros(self.num_envs, num_actions, device=self.device)

    def _new_learner(self, obs: TensorDict) -> PPO:
        env_stub = SimpleNamespace(num_envs=self.num_envs, num_actions=self.num_actions)
        # Under torchrun: rsl-rl's own multi-GPU PPO (gradients and KL averaged, learning rate from rank 0,
        # normaliser moments merged), every rank starting from rank 0's weights (distributed.py).
        cfg = self.cfg.rsl_rl_cfg() | {"multi_gpu": distributed.rsl_rl_multi_gpu_cfg()}
        learner = _quiet(PPO.construct_algorithm, obs, env_stub, cfg, self.device)
        if learner.is_multi_gpu:
            learner.broadcast_parameters()
        return learner

    def reset_arm(self, arm: int) -> None:
        obs = self._obs_template.expand(self.num_envs).clone()
        self.learners[arm] = self._new_learner(obs)
        if self.slices[arm] is not None:  # storage of the new learner is sized for every slot
            self.set_allocation(self.slices)

    def set_allocation(self, slices: list[slice | None]) -> None:
        assert len(slices) == self.num_arms
        for k, sl in enumerate(slices):
            if sl is None:
                continue
            n = sl.stop - sl.start
            st = self.learners[k].storage
            if st.num_envs != n:  # storage is preallocated per slot count
                obs = self._obs_template.expand(n).clone()
                self.learners[k].storage = RolloutStorage(
                    "rl", n, self.cfg.num_steps_per_env, obs, [self.num_actions], self.device
                )
        self.slices = list(slices)

    def act(self, obs: TensorDict) -> torch.Tensor:
        with matmul_precision(self.precision, self.device):
            for k in self.active_arms():
                sl = self.slices[k]
                self._actions[sl] = self.learners[k].act(obs[sl])
        return self._actions

    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        if self.cfg.reward_scale != 1.0:
            rewards = rewards * self.cfg.reward_scale
        for k in self.active_arms():
            sl = self.slices[k]
            sub = {"time_outs": extras["time_outs"][sl]} if "time_outs" in extras else {}
            self.learners[k].process_env_step(obs[sl], rewards[sl], dones[sl], sub)

    def compute_returns(self, obs: TensorDict) -> None:
        with matmul_precision(self.precision, self.device):
            for k in self.active_arms():
                self.learners[k].compute_returns(obs[self.slices[k]])

    def update(self) -> dict[int, dict[str, float]]:
        out = {}
        with matmul_precision(self.precision, self.device):
            for k in self.active_arms():
                losses, stats = self.learners[k].update()  # rsl-rl 6.x: (mean losses, optimizer/model stats)
                out[k] = losses | {"learning_rate": self.learners[k].learning_rate,
                                   "policy_std": stats["Model/mean_policy_std"]}
        return out

    def act_inference(self, obs: TensorDict, arm: int) -> torch.Tensor:
        return self.learners[arm].actor(obs, stochastic_output=False)

    def arm_state_dict(self, arm: int) -> dict:
        d = self.learners[arm].save()
        d["learning_rate"] = self.learners[arm].learning_rate
        return d

    def load_arm_state_dict(self, arm: int, state: dict) -> None:
        self.learners[arm].load(state, None, strict=True)
        self.learners[arm].learning_rate = state.get("learning_rate", self.learners[arm].learning_rate)

    def policy(self, arm: int) -> torch.nn.Module:
        return self.learners[arm].get_policy()


__all__ = ["ArmBank", "PPOConfig", "StockArmBank", "matmul_precision"]
