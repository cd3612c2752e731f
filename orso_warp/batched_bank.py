"""The batched arm bank: K PPO learners as stacked tensors, one batched pass for all arms.

Built along rsl-rl's own lines, one room per job:

- ``stacked_models.py``  the K actor-critics (one flat parameter row per arm) and their normalisers
- ``slot_storage.py``    rollout buffers in env-slot layout, the block layout, GAE, minibatch indices
- ``stacked_ppo.py``     the stacked PPO update (adaptive LR, clipping, Adam) and optimizer state

This file is the ``ArmBank`` on top: it copies the env's tensors into static inputs and runs each of
act / process_env_step / compute_returns / update as one CUDA graph (``GraphedCall``), captured once
(allocations change index buffers only, never shapes). Checkpoints are rsl-rl's own format.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import chain
from types import SimpleNamespace

import torch
from tensordict import TensorDict

from orso_warp import distributed
from orso_warp.arms import ArmBank, PPOConfig, matmul_precision
from orso_warp.compiled import compiled
from orso_warp.cuda_graphs import GraphedCall
from orso_warp.host_copy import HostCopy
from orso_warp.slot_storage import SlotRolloutStorage
from orso_warp.stacked_models import StackedActorCritic, log_prob
from orso_warp.stacked_ppo import StackedPPO


class BatchedArmBank(ArmBank):
    """K rsl-rl PPO learners run as batched tensor ops over arm-blocked slots; see the module docstring.

    Test hooks (eager path only): ``forced_actions`` ((num_envs, num_actions) or None) replaces the
    sampled actions of the next ``act`` calls; ``permutation_fn(arm, n_used)`` returns the minibatch
    permutation of ``range(n_used)`` that rsl-rl's ``torch.randperm`` would have drawn for that arm.
    """

    def __init__(self, num_arms: int, obs: TensorDict, num_actions: int, cfg: PPOConfig, device: str | torch.device,
                 *, use_cuda_graphs: bool = True, blocks_per_arm: int | None = None, precision: str = "fp32",
                 max_active_arms: int | None = None, slot_group: int | None = None, compile: bool = False,
                 compile_mode: str = "default"):
        self.num_arms = num_arms
        self.precision = precision
        """fp32 or tf32 matmuls (``arms.matmul_precision``), set while each graph is captured or run eagerly;
        bf16: the hidden layers in bfloat16 (``StackedActorCritic.hidden_dtype``), the rest as tf32."""
        self.compile = compile
        """torch.compile the rollout's policy step and the update's minibatch and optimizer step (compiled.py)."""
        self.num_envs = N = obs.batch_size[0]
        self.num_actions = A = num_actions
        self.num_steps = cfg.num_steps_per_env
        self.cfg = cfg
        self.device = dev = torch.device(device)
        self.use_cuda_graphs = use_cuda_graphs and dev.type == "cuda"
        self.forced_actions: torch.Tensor | None = None
        self.permutation_fn: Callable[[int, int], torch.Tensor] | None = None
        self.models = StackedActorCritic(num_arms, obs, num_actions, cfg, dev,
                                         hidden_dtype=torch.bfloat16 if precision == "bf16" else torch.float32)
        self.storage = SlotRolloutStorage(num_arms, N, self.num_steps, self.models.obs_dim, self.models.shared_obs,
                                          num_actions, cfg.num_mini_batches, dev, blocks_per_arm, max_active_arms,
                                          slot_group)
        self.ppo = StackedPPO(self.models, self.storage, cfg, compile=compile, compile_mode=compile_mode)
        self._policy_sample = compiled(self.policy_sample, "BatchedArmBank.policy_sample", compile, compile_mode)
        self.slices: list[slice | None] = [None] * num_arms
        self._host_step = 0
        self._stats, self._stats_arms = HostCopy(), []

        # Static inputs and outputs of the graphed functions
        D = self.models.obs_dim
        self._in_obs = {"actor": torch.zeros(N, D["actor"], device=dev)}
        self._in_obs["critic"] = self._in_obs["actor"] if self.models.shared_obs else torch.zeros(N, D["critic"], device=dev)
        self._in_rew, self._in_done, self._in_timeout = (torch.zeros(N, device=dev) for _ in range(3))
        self._noise = torch.zeros(N, A, device=dev)
        self._actions = torch.zeros(N, A, device=dev)

        stream = torch.cuda.Stream(device=dev) if self.use_cuda_graphs else None
        hint = "Construct the bank with use_cuda_graphs=False to run the eager path."

        def graphed(fn: Callable[[], None], name: str, enabled: bool = True) -> GraphedCall[None]:
            def run() -> None:
                with matmul_precision(self.precision, self.device):
                    fn()

            return GraphedCall(run, f"BatchedArmBank.{name}", stream, enabled=self.use_cuda_graphs and enabled, hint=hint)

        self._g_act = graphed(self._act_impl, "act")
        self._g_step = graphed(self._process_impl, "process_env_step")
        self._g_returns = graphed(self._returns_impl, "compute_returns")
        # Under torchrun the update holds collectives (gradient, KL, normaliser): it runs eagerly there.
        self._g_update = graphed(lambda: self.ppo.update(self.permutation_fn), "update",
                                 enabled=not distributed.is_distributed())
        self._broadcast_parameters()

    def compile_errors(self) -> dict[str, str]:
        """With ``compile``: each compiled function that fell back to eager, and why (empty: all compiled)."""
        fns = (self._policy_sample, self.ppo._minibatch_loss, self.ppo._optimizer_step)
        return {f.name: f.error for f in fns if getattr(f, "error", None)}

    def _broadcast_parameters(self) -> None:
        """Every rank starts from rank 0's weights and normalisers (rsl-rl's ``broadcast_parameters``)."""
        m = self.models
        distributed.broadcast_tensors_([m.flat.detach(), *(t for nz in m.norm.values() for t in nz.values())])

    # -- checkpoints (rsl-rl format) ------------------------------------------------------------------
    def arm_state_dict(self, arm: int) -> dict:
        m, ppo = self.models, self.ppo
        actor, critic = m.export_models(arm)
        lr = float(ppo.learning_rate[arm])
        opt = torch.optim.Adam(chain(actor.parameters(), critic.parameters()), lr=lr)
        step = float(ppo.adam_step[arm])
        if step > 0:
            params = list(chain(actor.parameters(), critic.parameters()))
            for p, (_, name, shape, off, size) in zip(params, m.layout):
                opt.state[p] = {
                    "step": torch.tensor(step, dtype=torch.float32),
                    "exp_avg": m.from_flat(name, shape, ppo.exp_avg[arm, off : off + size]),
                    "exp_avg_sq": m.from_flat(name, shape, ppo.exp_avg_sq[arm, off : off + size]),
                }
        return {"actor_state_dict": actor.state_dict(), "critic_state_dict": critic.state_dict(),
                "optimizer_state_dict": opt.state_dict(), "learning_rate": lr}

    @torch.no_grad()
    def load_arm_state_dict(self, arm: int, state: dict) -> None:
        m, ppo = self.models, self.ppo
        actor, critic = m.blank_models()
        actor.load_state_dict(state["actor_state_dict"], strict=True)
        critic.load_state_dict(state["critic_state_dict"], strict=True)
        m.import_models(arm, actor, critic)
        params = list(chain(actor.parameters(), critic.parameters()))
        opt = torch.optim.Adam(params, lr=float(self.cfg.learning_rate))
        opt.load_state_dict(state["optimizer_state_dict"])
        step = 0.0
        for p, (_, name, _, off, size) in zip(params, m.layout):
            st = opt.state.get(p, {})
            mo, v = st.get("exp_avg"), st.get("exp_avg_sq")
            ppo.exp_avg[arm, off : off + size].copy_(m.to_flat(name, mo) if mo is not None else 0.0)
            ppo.exp_avg_sq[arm, off : off + size].copy_(m.to_flat(name, v) if v is not None else 0.0)
            if "step" in st:
                step = float(st["step"])
        ppo.adam_step[arm] = step
        ppo.learning_rate[arm] = float(state.get("learning_rate", opt.param_groups[0]["lr"]))

    @torch.no_grad()
    def reset_arm(self, arm: int) -> None:
        """Fresh learner in arm ``arm`` (in place: captured graphs keep their addresses)."""
        self.models.reset_arm(arm)
        self.ppo.reset_arm(arm)
        self._broadcast_parameters()

    def policy(self, arm: int) -> torch.nn.Module:
        """rsl-rl ``MLPModel`` actor with arm ``arm``'s weights and normaliser (usable without orso-warp)."""
        return self.models.export_models(arm)[0]

    def stock_learner(self, arm: int):
        """A stock rsl-rl ``PPO`` initialised from arm ``arm`` (for export or comparison)."""
        from rsl_rl.algorithms import PPO

        from orso_warp.arms import _quiet

        stub = SimpleNamespace(num_envs=self.num_envs, num_actions=self.num_actions)
        obs = self.models.obs_template.expand(self.num_envs).clone()
        ppo = _quiet(PPO.construct_algorithm, obs, stub, self.cfg.rsl_rl_cfg(), str(self.device))
        ppo.load(self.arm_state_dict(arm), None, strict=True)
        ppo.learning_rate = float(self.ppo.learning_rate[arm])
        return ppo

    def set_allocation(self, slices: list[slice | None]) -> None:
        self.storage.set_allocation(slices)
        self.slices = list(slices)

    # -- rollout ---------------------------------------------------------------------------------------
    def _rollout_forward(self, with_actor: bool) -> tuple[torch.Tensor | None, torch.Tensor]:
        """Actor mean (N, A) and critic value (N,) for every slot of the static obs inputs."""
        m, st = self.models, self.storage
        arm = st.r_arm
        P = m.pieces(m.flat.detach()[st.weight_rows(arm)])
        obs_a = self._in_obs["actor"][st.r_slot]
        obs_c = obs_a if m.shared_obs else self._in_obs["critic"][st.r_slot]
        x = m.paired_input(m.normalize("actor", obs_a, arm), m.normalize("critic", obs_c, arm), m.one_set(P))
        mu, v = m.forward(P, x)
        v = v.reshape(-1)[st.slot_pos] * st.owned
        return (mu.reshape(-1, self.num_actions)[st.slot_pos] if with_actor else None), v

    def _copy_obs(self, obs: TensorDict) -> None:
        for net in ("actor",) if self.models.shared_obs else ("actor", "critic"):
            o = 0
            for g in self.models.obs_groups[net]:
                d = obs[g].shape[-1]
                self._in_obs[net][:, o : o + d].copy_(obs[g])
                o += d

    def policy_sample(self, noise: torch.Tensor, forced: torch.Tensor | None = None
                      ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Actions (N, A) = mean + std x ``noise`` (or ``forced``), zero on unowned slots; the actor's mean,
        the value (N,), the actions' log-probability (N,) and every arm's std (K, A)."""
        m, st = self.models, self.storage
        mu, v = self._rollout_forward(with_actor=True)
        std_arm = m.arm_std(m.flat.detach())
        std = std_arm[st.slot_arm_c]
        a = (forced if forced is not None else mu + std * noise) * st.owned[:, None]
        return a, mu, v, log_prob(a, mu, std), std_arm

    def _act_impl(self) -> None:
        m, st = self.models, self.storage
        with torch.no_grad():
            if self.forced_actions is not None:  # test hook: the eager function
                a, mu, v, logp, std_arm = self.policy_sample(self._noise, self.forced_actions.to(self.device))
            else:
                a, mu, v, logp, std_arm = self._policy_sample(self._noise.normal_())
            i = st.step
            self._actions.copy_(a)
            st.obs["actor"].index_copy_(0, i, self._in_obs["actor"][None])
            if not m.shared_obs:
                st.obs["critic"].index_copy_(0, i, self._in_obs["critic"][None])
            st.actions.index_copy_(0, i, a[None])
            st.values.index_copy_(0, i, v[None])
            st.logp.index_copy_(0, i, logp[None])
            st.mu.index_copy_(0, i, mu[None])
            self.ppo.old_std.copy_(std_arm)

    def act(self, obs: TensorDict) -> torch.Tensor:
        if self._host_step >= self.num_steps:
            raise OverflowError("Rollout buffer overflow: call update() before collecting more steps.")
        if self.use_cuda_graphs and (self.forced_actions is not None or self.permutation_fn is not None):
            raise RuntimeError("forced_actions / permutation_fn are test hooks of the eager path (use_cuda_graphs=False).")
        self._copy_obs(obs)
        self._g_act()
        return self._actions

    def _process_impl(self) -> None:
        st = self.storage
        with torch.no_grad():
            i = st.step
            v = st.values.index_select(0, i)[0]
            r = self._in_rew * self.cfg.reward_scale + self.cfg.gamma * (v * self._in_timeout)  # time-outs bootstrap, as rsl-rl
            st.rewards.index_copy_(0, i, r[None])
            st.dones.index_copy_(0, i, self._in_done[None])
            st.step.add_(1)

    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        self._take_step_outputs(rewards, dones, extras)
        self._g_step()
        self._host_step += 1

    def _take_step_outputs(self, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        """An env step's rewards, dones and time-outs into the static inputs the storage writes read."""
        self._in_rew.copy_(rewards)
        self._in_done.copy_(dones)
        if "time_outs" in extras:
            self._in_timeout.copy_(extras["time_outs"])
        else:
            self._in_timeout.zero_()

    # -- the fused rollout step (collector.py with fused_rollout): the same work inside the env step's graphs
    def policy_step(self) -> torch.Tensor:
        """``act``'s device work on the observations already in place (``store_step`` put them there), without a
        graph of its own: ``OrsoEnv.step_fused`` captures it into the step's actions graph."""
        with matmul_precision(self.precision, self.device):
            self._act_impl()
        return self._actions

    def store_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        """``process_env_step``'s device work, and the next step's observations put in place, without a graph
        of its own (``step_fused`` captures it into the after-physics graph). The host's step count is set by
        ``end_fused_rollout``."""
        self._take_step_outputs(rewards, dones, extras)
        self._process_impl()
        self._copy_obs(obs)

    def begin_fused_rollout(self, obs: TensorDict) -> None:
        """The rollout's first observations in place for ``policy_step``."""
        if self.forced_actions is not None or self.permutation_fn is not None:
            raise RuntimeError("forced_actions / permutation_fn are test hooks of act() (not of the fused rollout).")
        if self._host_step != 0:
            raise RuntimeError(f"a fused rollout started after {self._host_step} rollout steps")
        self._copy_obs(obs)

    def end_fused_rollout(self) -> None:
        """After ``num_steps`` fused steps: the returns from the last observations (in place), as compute_returns."""
        self._host_step = self.num_steps
        self._g_returns()

    def _returns_impl(self) -> None:
        with torch.no_grad():
            _, last_values = self._rollout_forward(with_actor=False)
            self.storage.compute_returns(last_values, self.cfg.gamma, self.cfg.lam)

    def compute_returns(self, obs: TensorDict) -> None:
        self._copy_obs(obs)
        self._g_returns()

    # -- update ----------------------------------------------------------------------------------------
    def update(self) -> dict[int, dict[str, float]]:
        self.start_update()
        return self.update_stats()

    def start_update(self) -> None:
        if self._host_step != self.num_steps:
            raise RuntimeError(f"update() after {self._host_step} of {self.num_steps} rollout steps")
        self._g_update()
        self._host_step = 0
        # What the host reads of an update: mean losses, learning rate and (rsl-rl's Model/mean_policy_std) the
        # mean action std of the last minibatch, per arm, in one transfer (read by update_stats)
        n_updates = self.cfg.num_learning_epochs * self.cfg.num_mini_batches
        std = self.ppo.last_std.mean(1, keepdim=True).double()
        self._stats.start(torch.cat([self.ppo.loss_sums / n_updates, self.ppo.learning_rate[:, None], std], 1))
        self._stats_arms = self.active_arms()

    def update_stats(self) -> dict[int, dict[str, float]]:
        host = self._stats.get()
        return {k: {"value": float(host[k, 0]), "surrogate": float(host[k, 1]), "entropy": float(host[k, 2]),
                    "learning_rate": float(host[k, 3]), "policy_std": float(host[k, 4])} for k in self._stats_arms}

    @torch.no_grad()
    def act_inference(self, obs: TensorDict, arm: int) -> torch.Tensor:
        m = self.models
        x = torch.cat([obs[g] for g in m.obs_groups["actor"]], dim=-1).to(self.device)
        k = torch.tensor([arm], device=self.device)
        P = m.pieces(m.flat.detach()[k])
        xa = m.normalize("actor", x[None], k)
        return m.forward(P, m.paired_input(xa, xa, one_set=True))[0][0]  # (the critic's half unused)


__all__ = ["BatchedArmBank"]
