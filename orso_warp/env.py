"""The batched env: a task on a ``BatchedSim``, following rsl-rl 6.x's VecEnv contract.

``step(actions)`` applies actions, runs physics, computes termination, rewards (one reward function
per block of env slots: ORSO trains K policies on K blocks of one batch), the task metric, and
auto-resets finished worlds inside the step, as rsl-rl expects. Everything stays on the device: no
per-step host sync. Episode task metrics of finished worlds are reported in
``extras["episode_metric"]`` (NaN where no episode ended) and this step's per-world task metric in
``extras["task_metric"]``, for the caller to aggregate.

With ``capture_env_step`` a CUDA step is three graph launches: the actions part, the physics graph
(``BatchedSim``) and the after-physics part (captured once per reward-slot layout), instead of ~50-100
launches from Python.
``step_fused`` is the same step with a caller's device work (ORSO's learners) inside the first and the
last of those graphs.
"""

from __future__ import annotations

import warnings
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
import warp as wp
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from orso_warp.cuda_graphs import GraphedCall
from orso_warp.env_kernels import (
    NONFINITE_ACTIONS,
    UNSTABLE,
    apply_actions_kernel,
    episode_ends_kernel,
    episode_metrics_kernel,
)
from orso_warp.sim import BatchedSim, load_mjcf
from orso_warp.task import RewardFn, Task, get_task

PolicyStep = Callable[[], torch.Tensor]
"""``step_fused``'s source of actions: device work returning the (num_envs, num_actions) actions."""
StepConsumer = Callable[[TensorDict, torch.Tensor, torch.Tensor, dict], None]
"""``step_fused``'s reader of a step's outputs: ``consume(obs, rewards, dones, extras)``, device work."""

MAX_STEP_GRAPHS = 16
"""Step graphs kept per env (one per reward-slot layout; ORSO's layouts change between selection steps)."""


@dataclass
class EnvConfig:
    """Batch and device of one env."""

    num_envs: int = 4096
    device: str | None = None
    """"cpu", "cuda", "cuda:N" or None (CUDA when present, else CPU)."""
    seed: int = 0
    use_cuda_graph: bool = True
    """Replay the physics steps from a CUDA graph (Warp's CPU graphs on the CPU)."""
    capture_env_step: bool = True
    """On CUDA, also capture the step's torch work (actions, observations, rewards, termination, resets)
    as CUDA graphs, one per reward-slot layout. Reward code then runs from the graph: Python inside it
    runs once, at capture (see orso_warp/cuda_graphs.py). A step that cannot be captured runs eagerly.
    tests/test_step_graphs.py (CUDA only) checks the graphed step against the eager one; without it
    the env loop of the small tasks is host-bound (docs/benchmarks.md: cartpole 0.35 of physics only
    eager, 1.00 captured, 4096 worlds on an H200)."""
    strict_actions: bool = False
    """Raise on non-finite actions (one host sync per step). Off in training: NaNs are zeroed and counted."""
    return_final_obs: bool = False
    """Put the last observation of finished episodes (before auto-reset) in ``extras["final_obs"]``."""
    warn_without_reward: bool = True
    """Warn (once) when the env is stepped with no reward bound: every reward is 0 and nothing would learn.
    Off for the package's own reward-free rollouts (validation, evaluation, play)."""


class RewardSlot:
    """One reward function bound to a contiguous block of env slots.

    ``fn(state)`` gets the block's reward state; a function with ``masks_unstable_worlds = True`` (the
    sandbox's guard, ``candidates.GuardedReward``) is called ``fn(state, unstable)`` with the block's (n,)
    bool mask of worlds whose physics diverged this step, so their NaNs are not blamed on the reward.
    """

    def __init__(self, block: slice, fn: RewardFn, name: str = "reward"):
        self.block, self.fn, self.name = block, fn, name


class OrsoEnv(VecEnv):
    """``num_envs`` worlds of one task. Observation group "policy" is (num_envs, task.num_obs)."""

    def __init__(self, task: Task | str, cfg: EnvConfig | None = None):
        self.task = get_task(task) if isinstance(task, str) else task
        self.cfg = cfg or EnvConfig()
        t = self.task
        mjm = load_mjcf(t.mjcf, t.physics)
        self.sim = BatchedSim(
            mjm,
            self.cfg.num_envs,
            self.cfg.device,
            frame_skip=t.frame_skip,
            nconmax=t.nconmax,
            njmax=t.njmax,
            use_cuda_graph=self.cfg.use_cuda_graph,
        )
        self.mjm = mjm
        self.num_envs = self.cfg.num_envs
        self.device = self.sim.device
        self.num_actions = mjm.nu
        self.num_obs = t.num_obs
        self.max_episode_length = t.episode_length
        self.dt = self.sim.dt
        n, dev = self.num_envs, self.device
        self.dt_tensor = torch.tensor(self.dt, device=dev)
        """The control step as a 0-dim device tensor, for reward states (made once: torch.tensor(...) in
        the step would be a blocking host-to-device copy, a host sync on every step)."""
        self.generator = torch.Generator(device=dev)
        self.generator.manual_seed(self.cfg.seed)
        scale = torch.as_tensor(t.action_scale, dtype=torch.float32, device=dev)
        self.action_scale = scale.expand(self.num_actions).clone()
        # Persistent per-world buffers, (N, ...): saved and restored with the sim state.
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=dev)
        self.metric_sum = torch.zeros(n, device=dev)
        self.actions = torch.zeros(n, self.num_actions, device=dev)
        self.buffers: dict[str, torch.Tensor] = t.setup(self)
        # Per-step outputs, preallocated and overwritten in place.
        self.rew_buf = torch.zeros(n, device=dev)
        self.episode_metric = torch.full((n,), float("nan"), device=dev)
        self._counts = torch.zeros(2, dtype=torch.long, device=dev)
        self.unstable_count = self._counts[UNSTABLE]
        """Worlds reset because their simulation diverged or overflowed (0-dim, on the device)."""
        self.nonfinite_action_count = self._counts[NONFINITE_ACTIONS]
        """World-steps whose actions held NaN/Inf (zeroed before use)."""
        self.reward_slots: list[RewardSlot] = []
        self.reward_state: dict[str, torch.Tensor] = {}
        self.last_terminated = torch.zeros(n, dtype=torch.bool, device=dev)
        self._actions_in = torch.zeros(n, self.num_actions, device=dev)
        """The step's actions, copied in: the address the captured graph reads."""
        # capture_env_step: the work before and after the physics graph is captured too (CUDA graphs), so
        # a step is three graph launches instead of ~50-100 kernel launches from Python.
        self._capture_step = self.device.type == "cuda" and self.cfg.use_cuda_graph and self.cfg.capture_env_step
        self._apply_actions_graphed = GraphedCall(
            self._apply_actions, f"{t.name} actions", self.sim.torch_stream, enabled=self._capture_step,
            fallback_to_eager=True,
        )  # fmt: skip
        self._checked_kernels: set[wp.Kernel] = set()
        """Kernels launched once with full argument checks (see ``launch_kernel``)."""
        self._after_physics_graphs: OrderedDict[tuple, tuple[GraphedCall, list]] = OrderedDict()
        self._policy_step_graphs: dict[int, tuple[GraphedCall, PolicyStep]] = {}
        """``step_fused``'s actions part, one per policy step function (the collector's one)."""
        self.reset_all()

    # -- reward plumbing --------------------------------------------------------------------------
    def set_reward_slots(self, slots: list[RewardSlot]) -> None:
        """Bind reward functions to disjoint blocks of slots; uncovered slots get reward 0."""
        covered = torch.zeros(self.num_envs, dtype=torch.bool)
        for s in slots:
            if s.block.start < 0 or s.block.stop > self.num_envs or s.block.start >= s.block.stop:
                raise ValueError(f"reward block {s.block} outside 0..{self.num_envs}")
            if covered[s.block].any():
                raise ValueError(f"reward block {s.block} overlaps another block")
            covered[s.block] = True
        self.reward_slots = list(slots)

    def sliced_reward_state(self, block: slice) -> dict[str, torch.Tensor]:
        """The reward state of a block of slots (views; constants passed whole). Untrusted code never gets
        these views: its guard hands it private copies (``sandbox.call_reward``), made inside this step."""
        constants = self.task.constant_state_names
        return {k: (v if k in constants else v[block]) for k, v in self.reward_state.items()}

    # -- VecEnv contract --------------------------------------------------------------------------
    def get_observations(self) -> TensorDict:
        return self._observation_groups(self.task.observations(self))

    def _observation_groups(self, policy_obs: torch.Tensor) -> TensorDict:
        """rsl-rl's observation TensorDict: the one group "policy"."""
        return TensorDict({"policy": policy_obs}, batch_size=[self.num_envs])

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        if actions.shape != (self.num_envs, self.num_actions):
            raise ValueError(
                f"{self.task.name}: actions must have shape ({self.num_envs}, {self.num_actions}), "
                f"got {tuple(actions.shape)}"
            )
        if self.cfg.strict_actions:
            finite_rows = torch.isfinite(actions).all(dim=1)
            if not bool(finite_rows.all()):
                rows = (~finite_rows).nonzero().flatten().tolist()[:8]
                raise ValueError(f"{self.task.name}: non-finite actions in env slots {rows}")
        if not self.reward_slots and self.cfg.warn_without_reward:
            self.cfg.warn_without_reward = False  # once per env
            warnings.warn(f"{self.task.name} env stepped without a reward (every reward is 0): pass make_env(..., "
                          "reward=...) or call env.set_reward_slots(...)", stacklevel=2)
        self._actions_in.copy_(actions)
        self._apply_actions_graphed()
        self.sim.step()
        after_physics = self._after_physics_call()
        obs, dones, extras, self.reward_state = after_physics()
        if after_physics.captured:  # the next replay overwrites these: hand out copies, as the eager path does
            obs, dones = obs.clone(), dones.clone()
            extras = {k: (v if v is self.episode_metric else v.clone()) for k, v in extras.items()}
        return self._observation_groups(obs), self.rew_buf, dones, extras

    def step_fused(self, policy_step: PolicyStep, consume: StepConsumer) -> None:
        """One step whose actions come from ``policy_step()`` and whose outputs go to ``consume(obs, rewards,
        dones, extras)``, both captured into the step's own graphs: the actions part holds the policy's forward
        pass and sampling, the after-physics part the learner's storage writes and the caller's sums. So an
        ORSO rollout step is three graph launches (``collector.py``, ``fused_rollout``), and the outputs need
        no copies: ``consume`` reads them inside the graph, before the next replay overwrites them.

        Both functions are device work only (their Python runs once, at capture; see cuda_graphs.py), and
        each must be the same function object on every call, or a graph is captured per call."""
        self._policy_step_call(policy_step)()
        self.sim.step()
        self.reward_state = self._after_physics_call(consume)()[3]

    def step_capture_errors(self) -> dict[str, str]:
        """Each of the step's graphs that could not be captured (it runs eagerly), and why."""
        calls = [self._apply_actions_graphed, *(c for c, _ in self._after_physics_graphs.values()),
                 *(c for c, _ in self._policy_step_graphs.values())]
        return {c.name: c.capture_error for c in calls if c.capture_error is not None}

    def _policy_step_call(self, policy_step: PolicyStep) -> GraphedCall:
        entry = self._policy_step_graphs.get(id(policy_step))
        if entry is None:
            def run() -> None:
                self._actions_in.copy_(policy_step())
                self._apply_actions()

            call = GraphedCall(run, f"{self.task.name} policy step and actions", self.sim.torch_stream,
                               enabled=self._capture_step, fallback_to_eager=True)
            # The entry holds the function, so its id in the key cannot be reused by another.
            entry = self._policy_step_graphs[id(policy_step)] = (call, policy_step)
        return entry[0]

    # -- the step, in two graphed parts around the physics graph --------------------------------
    def _apply_actions(self) -> None:
        """Clamp the policy's actions (non-finite ones zeroed and counted) and write them into ctrl."""
        self.launch_kernel(apply_actions_kernel, self._actions_in, self.action_scale, self.actions, self.sim.ctrl, self._counts)

    def _after_physics(self) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """Termination, rewards, task metric and auto-reset of the new physics state; the next observations."""
        if self.task.needs_kinematics:
            self.sim.forward_kinematics()
        self.task.post_physics(self)

        n, dev = self.num_envs, self.device
        unstable = self.sim.unstable_worlds()
        task_terminated = self._world_vector(self.task.terminated(self), torch.bool, "terminated")
        terminated, time_outs, dones = (torch.empty(n, dtype=torch.bool, device=dev) for _ in range(3))
        self.launch_kernel(episode_ends_kernel, task_terminated, unstable, self.max_episode_length,
                           self.episode_length_buf, self._counts, terminated, time_outs, dones, self.last_terminated)  # fmt: skip

        metric_step = torch.nan_to_num(self._world_vector(self.task.task_metric(self), torch.float32, "task_metric"), nan=0.0)
        reward_state = self._compute_rewards(metric_step, unstable)
        episode_length = torch.empty(n, dtype=torch.long, device=dev)
        self.launch_kernel(episode_metrics_kernel, metric_step, unstable, dones, self.episode_length_buf,
                           self.task.metric_reduction == "mean", self.rew_buf, self.metric_sum, self.episode_metric,
                           episode_length)  # fmt: skip
        final_obs = self.task.observations(self) if self.cfg.return_final_obs else None

        self._reset(dones)
        extras = {
            "time_outs": time_outs,
            "terminated": terminated,
            "unstable": unstable,
            "task_metric": metric_step,
            "episode_metric": self.episode_metric,
            "episode_length": episode_length,
        }
        if final_obs is not None:
            extras["final_obs"] = final_obs
        return self.task.observations(self), dones, extras, reward_state

    def launch_kernel(self, kernel, *args) -> None:
        """One Warp kernel over the worlds (tasks use it too); torch tensors go in as zero-copy Warp arrays.

        The first launch of each kernel wraps them as ``wp.array`` (Warp checks dtypes and dimensions
        against the kernel's signature); later launches pass bare array descriptors, which skips those
        checks and most of the host cost of a launch (the per-step shapes and dtypes do not change).
        """
        checked = kernel in self._checked_kernels
        inputs = [wp.from_torch(a, return_ctype=checked) if isinstance(a, torch.Tensor) else a for a in args]
        wp.launch(kernel, dim=self.num_envs, inputs=inputs, device=self.sim.wp_device)
        self._checked_kernels.add(kernel)

    def _world_vector(self, t: torch.Tensor, dtype: torch.dtype, what: str) -> torch.Tensor:
        """A task function's (N,) output as a contiguous ``dtype`` tensor (checked on the host, no sync)."""
        if not isinstance(t, torch.Tensor) or t.shape != (self.num_envs,):
            got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
            raise ValueError(f"task {self.task.name!r}: {what} must be a ({self.num_envs},) tensor, got {got}")
        return t.to(dtype).contiguous()

    def _after_physics_call(self, consume: StepConsumer | None = None) -> GraphedCall:
        """The after-physics part for the current reward slots (one graph per slot layout and ``consume``,
        LRU-cached); with ``consume`` (``step_fused``), it is called on the step's outputs inside the graph."""
        graphs = self._after_physics_graphs
        key = (tuple((s.block.start, s.block.stop, id(s.fn)) for s in self.reward_slots), id(consume))
        entry = graphs.get(key)
        if entry is not None:
            graphs.move_to_end(key)  # most recently used
        else:
            names = ", ".join(s.name for s in self.reward_slots) or "no reward"
            fn = self._after_physics
            if consume is not None:
                def fn() -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor], dict[str, torch.Tensor]]:
                    out = self._after_physics()
                    consume(self._observation_groups(out[0]), self.rew_buf, out[1], out[2])
                    return out

            call = GraphedCall(
                fn, f"{self.task.name} env step ({names})", self.sim.torch_stream,
                enabled=self._capture_step, generators=(self.generator,), fallback_to_eager=True,
            )  # fmt: skip
            # The entry holds the reward functions (and consume), so their ids in the key cannot be reused.
            entry = graphs[key] = (call, [s.fn for s in self.reward_slots] + [consume])
            if len(graphs) > MAX_STEP_GRAPHS:
                graphs.popitem(last=False)  # the least recently used layout
        return entry[0]

    # -- internals --------------------------------------------------------------------------------
    def _compute_rewards(self, metric_step: torch.Tensor, unstable: torch.Tensor) -> dict[str, torch.Tensor]:
        """Each slot's reward into ``rew_buf``; returns the reward state they read. ``unstable`` (N,) bool:
        worlds whose physics diverged (their reward is zeroed afterwards, and guards do not blame them)."""
        self.reward_state = self.task.reward_state(self)
        self.reward_state["task_metric"] = metric_step
        self.rew_buf.zero_()
        for s in self.reward_slots:
            state = self.sliced_reward_state(s.block)
            r, _ = s.fn(state, unstable[s.block]) if getattr(s.fn, "masks_unstable_worlds", False) else s.fn(state)
            self.rew_buf[s.block] = r
        return self.reward_state

    def _reset(self, mask: torch.Tensor) -> None:
        """Reset the worlds in ``mask`` (N,) bool to the task's initial-state distribution."""
        self.sim.reset_worlds(mask)
        self.task.reset(self, mask)
        if self.task.needs_kinematics:  # body poses of the reset worlds must describe their new qpos
            self.sim.forward_kinematics()
        self.episode_length_buf.masked_fill_(mask, 0)
        self.metric_sum.masked_fill_(mask, 0.0)
        self.actions.masked_fill_(mask[:, None], 0.0)

    def reset_worlds(self, mask: torch.Tensor) -> TensorDict:
        """Reset the masked worlds now (e.g. slots that changed arm) and return fresh observations."""
        self._reset(mask)
        return self.get_observations()

    def reset_all(self) -> TensorDict:
        return self.reset_worlds(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))

    def reset(self) -> tuple[TensorDict, dict]:
        return self.reset_all(), {}

    def get_state(self) -> dict[str, torch.Tensor]:
        """Copy of every world's state: physics, episode counters and task buffers."""
        state = {f"sim/{k}": v for k, v in self.sim.get_state().items()}
        state["episode_length_buf"] = self.episode_length_buf.clone()
        state["metric_sum"] = self.metric_sum.clone()
        state["actions"] = self.actions.clone()
        state.update({f"task/{k}": v.clone() for k, v in self.buffers.items()})
        return state

    def set_state(self, state: dict[str, torch.Tensor]) -> None:
        self.sim.set_state({k[4:]: v for k, v in state.items() if k.startswith("sim/")})
        self.episode_length_buf.copy_(state["episode_length_buf"])
        self.metric_sum.copy_(state["metric_sum"])
        self.actions.copy_(state["actions"])
        for k, v in self.buffers.items():
            v.copy_(state[f"task/{k}"])

    def rand(self, *shape: int) -> torch.Tensor:
        """Uniform [0, 1) noise from the env's own seeded generator."""
        return torch.rand(*shape, device=self.device, generator=self.generator)

    def close(self) -> None:
        pass


def make_env(task: str | Task, num_envs: int = 64, device: str | None = None, seed: int = 0,
             reward: str | Path | RewardFn | list | None = None, **kwargs) -> OrsoEnv:
    """``make_env("cartpole", num_envs=64, device="cpu", reward="rewards/cartpole/human.py")``.

    ``reward`` (``candidates.reward_slots``): a candidate file, a function ``state -> (reward, components)``,
    ``"human"`` (the task's human reward), or a candidate set (a folder or a list of those), which splits
    the worlds into one contiguous block per candidate. None: no reward until ``set_reward_slots``.
    """
    env = OrsoEnv(task, EnvConfig(num_envs=num_envs, device=device, seed=seed, **kwargs))
    if reward is not None:
        from orso_warp.candidates import reward_slots

        env.set_reward_slots(reward_slots(reward, env.task, num_envs, env.device))
    return env
