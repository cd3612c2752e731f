"""The batched arm bank: K PPO learners as stacked tensors, one batched pass for all arms.

Every arm's actor and critic parameters live in one flat tensor ``flat`` (num_arms, num_params), in
rsl-rl's parameter order (actor then critic; Linear weights stored transposed, (in, out), for
``bmm``). Slots and minibatch samples are laid out in fixed-size *blocks*, each block belonging to
one arm; a forward pass gathers each block's arm parameters and runs ``baddbmm`` over all blocks at
once. The block counts are padded to a static maximum, so allocations that change between selection
steps only rewrite index buffers in place: shapes never change and CUDA graphs are captured once.

Semantics follow rsl-rl 6.x ``PPO`` with ``MLPModel`` actor/critic, ``GaussianDistribution``
(scalar std parameter clamped to [1e-6, 1e6]), ``EmpiricalNormalization`` (eps 1e-2) and
``RolloutStorage.mini_batch_generator`` (one permutation of all ``L = n*T`` samples, reused by every
epoch; minibatch i is positions ``[i*L // nm, (i+1)*L // nm)`` of it, so sizes differ by at most one),
per arm: advantages normalised over the arm's whole rollout, adaptive learning rate from the arm's
own mean KL of each minibatch, actor and critic gradient norms clipped separately, Adam with per-arm
step counts and learning rates. Reported losses are rsl-rl 6.x's: "entropy" is the entropy *loss*
(minus the mean entropy).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import chain
from types import SimpleNamespace

import torch
from rsl_rl.models import MLPModel
from rsl_rl.utils import resolve_nn_activation
from tensordict import TensorDict

from orso_warp.arms import ArmBank, PPOConfig
from orso_warp.cuda_graphs import GraphedCall

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
_ENTROPY_CONST = 0.5 + 0.5 * math.log(2 * math.pi)
_NORM_EPS = 1e-2  # EmpiricalNormalization's default, as MLPModel builds it
_STD_RANGE = (1e-6, 1e6)  # GaussianDistribution's default clamp
_ADAM_BETAS = (0.9, 0.999)
_ADAM_EPS = 1e-8


class BatchedArmBank(ArmBank):
    """K rsl-rl PPO learners run as batched tensor ops over arm-blocked slots; see the module docstring.

    Test hooks (eager path only): ``forced_actions`` ((num_envs, num_actions) or None) replaces the
    sampled actions of the next ``act`` calls; ``permutation_fn(arm, n_used)`` returns the minibatch
    permutation of ``range(n_used)`` that rsl-rl's ``torch.randperm`` would have drawn for that arm.
    """

    def __init__(
        self,
        num_arms: int,
        obs: TensorDict,
        num_actions: int,
        cfg: PPOConfig,
        device: str | torch.device,
        *,
        use_cuda_graphs: bool = True,
        blocks_per_arm: int = 4,
    ):
        self.num_arms = K = num_arms
        self.num_envs = N = obs.batch_size[0]
        self.num_actions = A = num_actions
        self.cfg = cfg
        self.device = torch.device(device)
        self.use_cuda_graphs = use_cuda_graphs and self.device.type == "cuda"
        self.forced_actions: torch.Tensor | None = None
        self.permutation_fn: Callable[[int, int], torch.Tensor] | None = None
        rcfg = cfg.rsl_rl_cfg()
        alg = rcfg["algorithm"]
        if alg["schedule"] not in ("adaptive", "fixed"):
            raise ValueError(f"Unknown schedule {alg['schedule']!r}")
        self._obs_groups = {"actor": rcfg["obs_groups"]["actor"], "critic": rcfg["obs_groups"]["critic"]}
        self._shared_obs = self._obs_groups["actor"] == self._obs_groups["critic"]
        self._obs_template = obs[:1].clone().to(self.device)
        self._act = resolve_nn_activation(cfg.activation)
        T = self.num_steps = cfg.num_steps_per_env
        nm = cfg.num_mini_batches
        dev = self.device

        # Parameter layout: rsl-rl parameter order, actor then critic
        models = [self._new_models() for _ in range(K)]
        self._layout: list[tuple[str, str, tuple[int, ...], int, int]] = []  # (net, name, rsl shape, offset, size)
        off = 0
        for net, model in zip(("actor", "critic"), models[0]):
            for name, p in model.named_parameters():
                self._layout.append((net, name, tuple(p.shape), off, p.numel()))
                off += p.numel()
            if net == "actor":
                self.num_actor_params = off
        self.num_params = off
        self._sizes = [e[4] for e in self._layout]
        self._linear = {
            net: [(e[1], e[2]) for e in self._layout if e[0] == net and e[1].startswith("mlp.") and len(e[2]) == 2]
            for net in ("actor", "critic")
        }
        self._std_index = next(i for i, e in enumerate(self._layout) if e[1] == "distribution.std_param")

        # Learner state (all written in place only: captured graphs hold these addresses)
        self.flat = torch.zeros(K, self.num_params, device=dev, requires_grad=True)
        """(num_arms, num_params) actor+critic parameters of every arm."""
        self.exp_avg = torch.zeros(K, self.num_params, device=dev)
        self.exp_avg_sq = torch.zeros(K, self.num_params, device=dev)
        self.adam_step = torch.zeros(K, dtype=torch.float64, device=dev)
        """(num_arms,) Adam step count (float64 like the Python float torch.optim.Adam computes with)."""
        self.learning_rate = torch.full((K,), float(cfg.learning_rate), dtype=torch.float64, device=dev)
        """(num_arms,) per-arm learning rate (float64 like rsl-rl's Python float)."""
        D = {net: sum(obs[g].shape[-1] for g in self._obs_groups[net]) for net in ("actor", "critic")}
        self._obs_dim = D
        self.norm = {
            net: {
                "mean": torch.zeros(K, D[net], device=dev),
                "var": torch.ones(K, D[net], device=dev),
                "std": torch.ones(K, D[net], device=dev),
                "count": torch.zeros(K, dtype=torch.long, device=dev),
            }
            for net in ("actor", "critic")
        }
        """Per-arm EmpiricalNormalization buffers of the actor and critic ((num_arms, obs_dim); count (num_arms,))."""
        with torch.no_grad():
            for k, (actor, critic) in enumerate(models):
                self._import_models(k, actor, critic)

        # Rollout storage in slot layout (num_steps, num_envs, ...): no rebuild when allocations change
        self.st_obs = {"actor": torch.zeros(T, N, D["actor"], device=dev)}
        self.st_obs["critic"] = self.st_obs["actor"] if self._shared_obs else torch.zeros(T, N, D["critic"], device=dev)
        self.st_actions = torch.zeros(T, N, A, device=dev)
        self.st_rewards = torch.zeros(T, N, device=dev)
        self.st_dones = torch.zeros(T, N, device=dev)
        self.st_values = torch.zeros(T, N, device=dev)
        self.st_logp = torch.zeros(T, N, device=dev)
        self.st_mu = torch.zeros(T, N, A, device=dev)
        self.st_returns = torch.zeros(T, N, device=dev)
        self.st_adv = torch.zeros(T, N, device=dev)
        self.old_std = torch.ones(K, A, device=dev)
        """(num_arms, num_actions) clamped std of each arm during the rollout."""
        self._step_t = torch.zeros(1, dtype=torch.long, device=dev)
        self._host_step = 0

        # Static inputs and outputs of the graphed functions
        self._in_obs = {"actor": torch.zeros(N, D["actor"], device=dev)}
        self._in_obs["critic"] = self._in_obs["actor"] if self._shared_obs else torch.zeros(N, D["critic"], device=dev)
        self._in_rew = torch.zeros(N, device=dev)
        self._in_done = torch.zeros(N, device=dev)
        self._in_timeout = torch.zeros(N, device=dev)
        self._noise = torch.zeros(N, A, device=dev)
        self._actions = torch.zeros(N, A, device=dev)
        self._loss_sums = torch.zeros(K, 3, dtype=torch.float64, device=dev)

        # Block layout: static block counts, contents rewritten by set_allocation
        bpa = max(1, blocks_per_arm)
        self.rollout_block = max(1, math.ceil(N / (bpa * K)))
        self.num_rollout_blocks = math.ceil(N / self.rollout_block) + K
        mb_max = math.ceil(T * N / nm)  # the largest minibatch: one arm holding every slot
        self.update_block = max(1, math.ceil(mb_max / (bpa * K)))
        self.num_update_blocks = math.ceil(mb_max / self.update_block) + K
        nbr, br, nbu, bu = self.num_rollout_blocks, self.rollout_block, self.num_update_blocks, self.update_block
        li = dict(dtype=torch.long, device=dev)
        self._r_arm = torch.zeros(nbr, **li)
        self._r_slot = torch.zeros(nbr, br, **li)
        self._slot_pos = torch.zeros(N, **li)
        self._slot_arm = torch.full((N,), K, **li)  # K: no arm
        self._slot_arm_c = torch.zeros(N, **li)
        self._owned = torch.zeros(N, device=dev)
        self._u_arm = torch.zeros(nbu, **li)
        self._u_pos = torch.zeros(nbu, bu, **li)
        self._u_mask = torch.zeros(nbu, bu, device=dev)
        self._arm_n = torch.zeros(K, **li)
        self._arm_start = torch.zeros(K, **li)
        self._arm_mb_lo = torch.zeros(K, nm, **li)
        """(num_arms, num_mini_batches) first permutation position of each minibatch of each arm."""
        self._arm_mb_size = torch.zeros(K, nm, **li)
        """(num_arms, num_mini_batches) rows of each minibatch of each arm (L // nm or L // nm + 1)."""
        self._arm_used = torch.zeros(K, **li)
        self._arm_active = torch.zeros(K, dtype=torch.bool, device=dev)
        self._perm = torch.zeros(K, T * N, **li)
        self.slices: list[slice | None] = [None] * K

        stream = torch.cuda.Stream(device=dev) if self.use_cuda_graphs else None
        hint = "Construct the bank with use_cuda_graphs=False to run the eager path."

        def graphed(fn: Callable[[], None], name: str) -> GraphedCall[None]:
            return GraphedCall(fn, f"BatchedArmBank.{name}", stream, enabled=self.use_cuda_graphs, hint=hint)

        self._g_act = graphed(self._act_impl, "act")
        self._g_step = graphed(self._process_impl, "process_env_step")
        self._g_returns = graphed(self._returns_impl, "compute_returns")
        self._g_update = graphed(self._update_impl, "update")

    # ----------------------------------------------------------------------------------------------
    # Models and checkpoints (rsl-rl format)

    def _new_models(self) -> tuple[MLPModel, MLPModel]:
        """Fresh rsl-rl actor and critic exactly as PPO.construct_algorithm builds them."""
        rcfg = self.cfg.rsl_rl_cfg()
        groups = self._obs_groups
        kw = {k: v for k, v in rcfg["actor"].items() if k != "class_name"}
        actor = MLPModel(self._obs_template, groups, "actor", self.num_actions, **kw)
        kw = {k: v for k, v in rcfg["critic"].items() if k != "class_name"}
        critic = MLPModel(self._obs_template, groups, "critic", 1, **kw)
        return actor.to(self.device), critic.to(self.device)

    def _blank_models(self) -> tuple[MLPModel, MLPModel]:
        """rsl-rl modules to copy weights into or out of, built without drawing from the global RNG:
        saving or loading a checkpoint must not shift the training's random stream (``--resume``
        replays it from the saved RNG state)."""
        devices = [self.device] if torch.device(self.device).type == "cuda" else []
        with torch.random.fork_rng(devices=devices):
            return self._new_models()

    def _to_flat(self, name: str, t: torch.Tensor) -> torch.Tensor:
        """An rsl-rl parameter (or its Adam moment) as its flat segment."""
        return (t.t() if name.endswith("weight") and t.dim() == 2 else t).reshape(-1)

    def _from_flat(self, name: str, shape: tuple[int, ...], seg: torch.Tensor) -> torch.Tensor:
        """Inverse of ``_to_flat``."""
        if name.endswith("weight") and len(shape) == 2:
            return seg.reshape(shape[1], shape[0]).t().contiguous()
        return seg.reshape(shape).clone()

    @torch.no_grad()
    def _import_models(self, k: int, actor: MLPModel, critic: MLPModel) -> None:
        """Copy arm k's parameters and normaliser buffers from rsl-rl models."""
        params = {("actor", n): p for n, p in actor.named_parameters()}
        params.update({("critic", n): p for n, p in critic.named_parameters()})
        for net, name, _, off, size in self._layout:
            self.flat[k, off : off + size].copy_(self._to_flat(name, params[(net, name)].detach()))
        for net, model in (("actor", actor), ("critic", critic)):
            if self.cfg.obs_normalization:
                nz = model.obs_normalizer
                self.norm[net]["mean"][k].copy_(nz._mean[0])
                self.norm[net]["var"][k].copy_(nz._var[0])
                self.norm[net]["std"][k].copy_(nz._std[0])
                self.norm[net]["count"][k].copy_(nz.count)

    @torch.no_grad()
    def _export_models(self, k: int) -> tuple[MLPModel, MLPModel]:
        """rsl-rl actor and critic holding arm k's parameters and normaliser."""
        actor, critic = self._blank_models()
        models = {"actor": actor, "critic": critic}
        sds = {net: m.state_dict() for net, m in models.items()}
        for net, name, shape, off, size in self._layout:
            sds[net][name] = self._from_flat(name, shape, self.flat[k, off : off + size].detach())
        if self.cfg.obs_normalization:
            for net in models:
                nz = self.norm[net]
                sds[net]["obs_normalizer._mean"] = nz["mean"][k][None].clone()
                sds[net]["obs_normalizer._var"] = nz["var"][k][None].clone()
                sds[net]["obs_normalizer._std"] = nz["std"][k][None].clone()
                sds[net]["obs_normalizer.count"] = nz["count"][k].clone()
        for net, m in models.items():
            m.load_state_dict(sds[net], strict=True)
        return actor, critic

    def arm_state_dict(self, arm: int) -> dict:
        actor, critic = self._export_models(arm)
        lr = float(self.learning_rate[arm])
        opt = torch.optim.Adam(chain(actor.parameters(), critic.parameters()), lr=lr)
        step = float(self.adam_step[arm])
        if step > 0:
            params = list(chain(actor.parameters(), critic.parameters()))
            for p, (_, name, shape, off, size) in zip(params, self._layout):
                opt.state[p] = {
                    "step": torch.tensor(step, dtype=torch.float32),
                    "exp_avg": self._from_flat(name, shape, self.exp_avg[arm, off : off + size]),
                    "exp_avg_sq": self._from_flat(name, shape, self.exp_avg_sq[arm, off : off + size]),
                }
        return {
            "actor_state_dict": actor.state_dict(),
            "critic_state_dict": critic.state_dict(),
            "optimizer_state_dict": opt.state_dict(),
            "learning_rate": lr,
        }

    @torch.no_grad()
    def load_arm_state_dict(self, arm: int, state: dict) -> None:
        actor, critic = self._blank_models()
        actor.load_state_dict(state["actor_state_dict"], strict=True)
        critic.load_state_dict(state["critic_state_dict"], strict=True)
        self._import_models(arm, actor, critic)
        params = list(chain(actor.parameters(), critic.parameters()))
        opt = torch.optim.Adam(params, lr=float(self.cfg.learning_rate))
        opt.load_state_dict(state["optimizer_state_dict"])
        step = 0.0
        for p, (_, name, _, off, size) in zip(params, self._layout):
            st = opt.state.get(p, {})
            m, v = st.get("exp_avg"), st.get("exp_avg_sq")
            self.exp_avg[arm, off : off + size].copy_(self._to_flat(name, m) if m is not None else 0.0)
            self.exp_avg_sq[arm, off : off + size].copy_(self._to_flat(name, v) if v is not None else 0.0)
            if "step" in st:
                step = float(st["step"])
        self.adam_step[arm] = step
        self.learning_rate[arm] = float(state.get("learning_rate", opt.param_groups[0]["lr"]))

    @torch.no_grad()
    def reset_arm(self, arm: int) -> None:
        """Fresh learner in arm ``arm`` (in place: captured graphs keep their addresses)."""
        actor, critic = self._new_models()
        self._import_models(arm, actor, critic)
        if not self.cfg.obs_normalization:  # _import_models copies the normaliser only when it is used
            for nz in self.norm.values():
                nz["mean"][arm].zero_()
                nz["var"][arm].fill_(1.0)
                nz["std"][arm].fill_(1.0)
                nz["count"][arm].zero_()
        self.exp_avg[arm].zero_()
        self.exp_avg_sq[arm].zero_()
        self.adam_step[arm] = 0.0
        self.learning_rate[arm] = float(self.cfg.learning_rate)
        self.old_std[arm].fill_(1.0)

    def policy(self, arm: int) -> torch.nn.Module:
        """rsl-rl ``MLPModel`` actor with arm ``arm``'s weights and normaliser (usable without orso-warp)."""
        return self._export_models(arm)[0]

    def stock_learner(self, arm: int):
        """A stock rsl-rl ``PPO`` initialised from arm ``arm`` (for export or comparison)."""
        from rsl_rl.algorithms import PPO

        from orso_warp.arms import _quiet

        stub = SimpleNamespace(num_envs=self.num_envs, num_actions=self.num_actions)
        obs = self._obs_template.expand(self.num_envs).clone()
        ppo = _quiet(PPO.construct_algorithm, obs, stub, self.cfg.rsl_rl_cfg(), str(self.device))
        ppo.load(self.arm_state_dict(arm), None, strict=True)
        ppo.learning_rate = float(self.learning_rate[arm])
        return ppo

    # ----------------------------------------------------------------------------------------------
    # Allocation

    def set_allocation(self, slices: list[slice | None]) -> None:
        K, N, T, nm = self.num_arms, self.num_envs, self.num_steps, self.cfg.num_mini_batches
        assert len(slices) == K
        br, bu = self.rollout_block, self.update_block
        r_arm = torch.zeros(self.num_rollout_blocks, dtype=torch.long)
        r_slot = torch.zeros(self.num_rollout_blocks, br, dtype=torch.long)
        slot_pos = torch.zeros(N, dtype=torch.long)
        slot_arm = torch.full((N,), K, dtype=torch.long)
        u_arm = torch.zeros(self.num_update_blocks, dtype=torch.long)
        u_pos = torch.zeros(self.num_update_blocks, bu, dtype=torch.long)
        u_mask = torch.zeros(self.num_update_blocks, bu)
        arm_n, arm_start = torch.zeros(K, dtype=torch.long), torch.zeros(K, dtype=torch.long)
        mb_lo, mb_size = torch.zeros(K, nm, dtype=torch.long), torch.zeros(K, nm, dtype=torch.long)
        rb = ub = 0
        for k, sl in enumerate(slices):
            if sl is None:
                continue
            start, n = sl.start or 0, sl.stop - (sl.start or 0)
            if n <= 0 or sl.stop > N or (sl.step or 1) != 1:
                raise ValueError(f"arm {k}: bad slice {sl}")
            if (slot_arm[start : sl.stop] != K).any():
                raise ValueError(f"arm {k}: slice {sl} overlaps another arm")
            L = n * T
            if L < nm:
                raise ValueError(f"arm {k}: {n} slots x {T} steps is fewer than {nm} minibatches")
            bounds = torch.arange(nm + 1) * L // nm  # rsl-rl 6.x: minibatch i = [i*L // nm, (i+1)*L // nm)
            mb_lo[k], mb_size[k] = bounds[:-1], bounds[1:] - bounds[:-1]
            mbs = int(mb_size[k].max())
            arm_n[k], arm_start[k] = n, start
            slot_arm[start : sl.stop] = k
            for j in range(math.ceil(n / br)):
                rows = torch.arange(j * br, min(n, (j + 1) * br))
                r_arm[rb] = k
                r_slot[rb, : len(rows)] = start + rows
                slot_pos[start + rows] = rb * br + torch.arange(len(rows))
                rb += 1
            for j in range(math.ceil(mbs / bu)):
                rows = torch.arange(j * bu, min(mbs, (j + 1) * bu))
                u_arm[ub] = k
                u_pos[ub, : len(rows)] = rows
                u_mask[ub, : len(rows)] = 1.0
                ub += 1
        assert rb <= self.num_rollout_blocks and ub <= self.num_update_blocks
        for dst, src in (
            (self._r_arm, r_arm),
            (self._r_slot, r_slot),
            (self._slot_pos, slot_pos),
            (self._slot_arm, slot_arm),
            (self._slot_arm_c, slot_arm.clamp(max=K - 1)),
            (self._owned, (slot_arm < K).float()),
            (self._u_arm, u_arm),
            (self._u_pos, u_pos),
            (self._u_mask, u_mask),
            (self._arm_n, arm_n),
            (self._arm_start, arm_start),
            (self._arm_mb_lo, mb_lo),
            (self._arm_mb_size, mb_size),
            (self._arm_used, arm_n * T),
            (self._arm_active, arm_n > 0),
        ):
            dst.copy_(src)
        self.slices = list(slices)

    # ----------------------------------------------------------------------------------------------
    # Batched networks

    def _pieces(self, F: torch.Tensor) -> dict[str, torch.Tensor]:
        """Split block-gathered parameters (blocks, num_params) into named (blocks, ...) views."""
        out = {}
        for (net, name, shape, _, _), piece in zip(self._layout, F.split(self._sizes, dim=1)):
            if name.endswith("weight") and len(shape) == 2:
                out[f"{net}.{name}"] = piece.view(-1, shape[1], shape[0])  # (blocks, in, out)
            elif name.endswith("bias"):
                out[f"{net}.{name}"] = piece.view(-1, 1, shape[0])  # (blocks, 1, out)
            else:
                out[f"{net}.{name}"] = piece
        return out

    def _mlp(self, net: str, P: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """(blocks, rows, in) -> (blocks, rows, out) through ``net``'s MLP with per-block weights."""
        layers = self._linear[net]
        for i, (wname, _) in enumerate(layers):
            x = torch.baddbmm(P[f"{net}.{wname[:-6]}bias"], x, P[f"{net}.{wname}"])
            if i < len(layers) - 1:
                x = self._act(x)
        return x

    def _normalize(self, net: str, x: torch.Tensor, arm: torch.Tensor) -> torch.Tensor:
        """Per-arm empirical normalisation of (blocks, rows, D) with each block's arm ``arm`` (blocks,)."""
        if not self.cfg.obs_normalization:
            return x
        nz = self.norm[net]
        return (x - nz["mean"][arm][:, None]) / (nz["std"][arm][:, None] + _NORM_EPS)

    @staticmethod
    def _log_prob(a: torch.Tensor, mu: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
        """torch.distributions.Normal.log_prob summed over the last dim."""
        return (-((a - mu) ** 2) / (2 * std**2) - std.log() - _LOG_SQRT_2PI).sum(-1)

    def _std(self, P: torch.Tensor) -> torch.Tensor:
        """Clamped std (..., A) from the std parameter piece."""
        return P.clamp(_STD_RANGE[0], _STD_RANGE[1])

    def _rollout_forward(self, with_actor: bool) -> tuple[torch.Tensor | None, torch.Tensor]:
        """Actor mean (N, A) and critic value (N,) for every slot of the static obs inputs."""
        arm = self._r_arm
        P = self._pieces(self.flat.detach()[arm])
        v = self._mlp("critic", P, self._normalize("critic", self._in_obs["critic"][self._r_slot], arm))
        v = v.reshape(-1)[self._slot_pos] * self._owned
        mu = None
        if with_actor:
            mu = self._mlp("actor", P, self._normalize("actor", self._in_obs["actor"][self._r_slot], arm))
            mu = mu.reshape(-1, self.num_actions)[self._slot_pos]
        return mu, v

    # ----------------------------------------------------------------------------------------------
    # Rollout

    def _copy_obs(self, obs: TensorDict) -> None:
        for net in ("actor",) if self._shared_obs else ("actor", "critic"):
            o, groups = 0, self._obs_groups[net]
            for g in groups:
                d = obs[g].shape[-1]
                self._in_obs[net][:, o : o + d].copy_(obs[g])
                o += d

    def _act_impl(self) -> None:
        with torch.no_grad():
            mu, v = self._rollout_forward(with_actor=True)
            std_arm = self._std(self.flat.detach()[:, self._layout[self._std_index][3] :][:, : self.num_actions])
            std = std_arm[self._slot_arm_c]
            if self.forced_actions is not None:
                a = self.forced_actions.to(self.device)
            else:
                a = mu + std * self._noise.normal_()
            a = a * self._owned[:, None]
            logp = self._log_prob(a, mu, std)
            i = self._step_t
            self._actions.copy_(a)
            self.st_obs["actor"].index_copy_(0, i, self._in_obs["actor"][None])
            if not self._shared_obs:
                self.st_obs["critic"].index_copy_(0, i, self._in_obs["critic"][None])
            self.st_actions.index_copy_(0, i, a[None])
            self.st_values.index_copy_(0, i, v[None])
            self.st_logp.index_copy_(0, i, logp[None])
            self.st_mu.index_copy_(0, i, mu[None])
            self.old_std.copy_(std_arm)

    def act(self, obs: TensorDict) -> torch.Tensor:
        if self._host_step >= self.num_steps:
            raise OverflowError("Rollout buffer overflow: call update() before collecting more steps.")
        if self.use_cuda_graphs and (self.forced_actions is not None or self.permutation_fn is not None):
            raise RuntimeError(
                "forced_actions / permutation_fn are test hooks of the eager path (use_cuda_graphs=False)."
            )
        self._copy_obs(obs)
        self._g_act()
        return self._actions

    def _process_impl(self) -> None:
        with torch.no_grad():
            i = self._step_t
            v = self.st_values.index_select(0, i)[0]
            r = self._in_rew + self.cfg.gamma * (v * self._in_timeout)
            self.st_rewards.index_copy_(0, i, r[None])
            self.st_dones.index_copy_(0, i, self._in_done[None])
            self._step_t.add_(1)

    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        self._in_rew.copy_(rewards)
        self._in_done.copy_(dones)
        if "time_outs" in extras:
            self._in_timeout.copy_(extras["time_outs"])
        else:
            self._in_timeout.zero_()
        self._g_step()
        self._host_step += 1

    def _arm_sum_slots(self, x: torch.Tensor) -> torch.Tensor:
        """Per-arm sum (K, ...) of a per-slot tensor (N, ...)."""
        out = torch.zeros(self.num_arms + 1, *x.shape[1:], dtype=x.dtype, device=self.device)
        return out.index_add(0, self._slot_arm, x)[: self.num_arms]

    def _returns_impl(self) -> None:
        with torch.no_grad():
            cfg, T = self.cfg, self.num_steps
            _, last_values = self._rollout_forward(with_actor=False)
            advantage = torch.zeros_like(last_values)
            for step in reversed(range(T)):
                next_values = last_values if step == T - 1 else self.st_values[step + 1]
                next_is_not_terminal = 1.0 - self.st_dones[step]
                delta = self.st_rewards[step] + next_is_not_terminal * cfg.gamma * next_values - self.st_values[step]
                advantage = delta + next_is_not_terminal * cfg.gamma * cfg.lam * advantage
                self.st_returns[step] = advantage + self.st_values[step]
            adv = self.st_returns - self.st_values
            # Normalise per arm over its whole rollout (std with Bessel correction), like rsl-rl per learner
            cnt = (self._arm_n * T).to(adv.dtype)
            mean = self._arm_sum_slots(adv.sum(0)) / cnt.clamp(min=1)
            d = adv - torch.cat([mean, mean.new_zeros(1)])[self._slot_arm]
            var = self._arm_sum_slots((d * d).sum(0)) / (cnt - 1).clamp(min=1)
            std = torch.cat([var.sqrt(), var.new_ones(1)])[self._slot_arm]
            self.st_adv.copy_(d / (std + 1e-8))

    def compute_returns(self, obs: TensorDict) -> None:
        self._copy_obs(obs)
        self._g_returns()

    # ----------------------------------------------------------------------------------------------
    # Update

    def _arm_mean(self, x: torch.Tensor, mask: torch.Tensor, i: int) -> torch.Tensor:
        """Per-arm mean (K,) of a per-row tensor (blocks, rows) of minibatch ``i``, rows outside ``mask`` excluded."""
        s = torch.zeros(self.num_arms, dtype=x.dtype, device=self.device)
        s = s.index_add(0, self._u_arm, (x * mask).sum(1))
        return s / self._arm_mb_size[:, i].clamp(min=1).to(x.dtype)

    def _update_impl(self) -> None:
        cfg, K, N, T, nm = self.cfg, self.num_arms, self.num_envs, self.num_steps, self.cfg.num_mini_batches
        L = T * N
        arm, mask = self._u_arm, self._u_mask
        active = self._arm_active
        b1, b2 = _ADAM_BETAS
        Pa = self.num_actor_params
        std_off = self._layout[self._std_index][3]
        with torch.no_grad():
            # Per-arm permutation of all L_k = n_k * T samples (rsl-rl draws one and reuses it every epoch)
            if self.permutation_fn is not None:
                self._perm.zero_()
                for k in range(K):
                    used = self.slices[k] is not None and int(self._arm_used[k])
                    if used:
                        self._perm[k, :used].copy_(self.permutation_fn(k, used))
            else:
                keys = torch.rand(K, L, device=self.device)
                pos = torch.arange(L, device=self.device)
                keys.masked_fill_(pos[None] >= self._arm_used[:, None], 2.0)
                self._perm.copy_(keys.argsort(dim=1))
            # Sample index (nm, blocks, rows) of every minibatch in the slot-layout storage; minibatch i
            # of arm k is permutation positions [lo_ki, lo_ki + size_ki), so its row mask depends on i
            n, start = self._arm_n[arm][:, None], self._arm_start[arm][:, None]
            lo, size = self._arm_mb_lo[arm].t()[:, :, None], self._arm_mb_size[arm].t()[:, :, None]  # (nm, blocks, 1)
            mb_mask = (mask.bool() & (self._u_pos < size)).float()  # (nm, blocks, rows)
            q = torch.where(mb_mask.bool(), lo + self._u_pos, 0)
            loc = self._perm.view(-1)[arm[:, None] * L + q]
            idx = (loc // n.clamp(min=1)) * N + start + loc % n.clamp(min=1)
            idx = torch.where(mb_mask.bool(), idx, 0)
            mb_xa = self._normalize("actor", self.st_obs["actor"].view(L, -1)[idx].flatten(0, 1), arm.repeat(nm))
            mb_xa = mb_xa.view(nm, *idx.shape[1:], -1)
            if self._shared_obs and not cfg.obs_normalization:
                mb_xc = mb_xa
            else:
                mb_xc = self._normalize("critic", self.st_obs["critic"].view(L, -1)[idx].flatten(0, 1), arm.repeat(nm))
                mb_xc = mb_xc.view(nm, *idx.shape[1:], -1)
            mb_act = self.st_actions.view(L, -1)[idx]
            mb_mu = self.st_mu.view(L, -1)[idx]
            mb_v, mb_ret = self.st_values.view(L)[idx], self.st_returns.view(L)[idx]
            mb_adv, mb_logp = self.st_adv.view(L)[idx], self.st_logp.view(L)[idx]
            old_std = self.old_std[arm][:, None]
            self._loss_sums.zero_()

        for _ in range(cfg.num_learning_epochs):
            for i in range(nm):
                P = self._pieces(self.flat.index_select(0, arm))  # backward: one index_add
                mu = self._mlp("actor", P, mb_xa[i])
                std = self._std(P[f"actor.{self._layout[self._std_index][1]}"])[:, None]
                values = self._mlp("critic", P, mb_xc[i]).squeeze(-1)

                # Adaptive learning rate from each arm's own mean KL on this minibatch
                if cfg.desired_kl is not None and cfg.schedule == "adaptive":
                    with torch.no_grad():
                        var_ratio = (old_std / std).pow(2)
                        t1 = ((mb_mu[i] - mu) / std).pow(2)
                        kl = (0.5 * (var_ratio + t1 - 1 - var_ratio.log())).sum(-1)
                        kl_mean = self._arm_mean(kl, mb_mask[i], i)
                        lr = self.learning_rate
                        hi = active & (kl_mean > cfg.desired_kl * 2.0)
                        lo = active & (kl_mean < cfg.desired_kl / 2.0) & (kl_mean > 0.0)
                        new = torch.where(hi, (lr / 1.5).clamp(min=1e-5), lr)
                        new = torch.where(lo, (lr * 1.5).clamp(max=1e-2), new)
                        lr.copy_(new)

                # PPO losses per arm
                logp = self._log_prob(mb_act[i], mu, std)
                ratio = torch.exp(logp - mb_logp[i])
                surrogate = -mb_adv[i] * ratio
                surrogate_clipped = -mb_adv[i] * torch.clamp(ratio, 1.0 - cfg.clip_param, 1.0 + cfg.clip_param)
                surrogate_loss = self._arm_mean(torch.max(surrogate, surrogate_clipped), mb_mask[i], i)
                value_clipped = mb_v[i] + (values - mb_v[i]).clamp(-cfg.clip_param, cfg.clip_param)
                value_losses = (values - mb_ret[i]).pow(2)
                value_losses_clipped = (value_clipped - mb_ret[i]).pow(2)
                value_loss = self._arm_mean(torch.max(value_losses, value_losses_clipped), mb_mask[i], i)
                std_arm = self._std(self.flat[:, std_off : std_off + self.num_actions])
                entropy = (_ENTROPY_CONST + std_arm.log()).sum(-1)
                loss = surrogate_loss + cfg.value_loss_coef * value_loss - cfg.entropy_coef * entropy
                (grad,) = torch.autograd.grad((loss * active).sum(), self.flat)

                with torch.no_grad():
                    # Clip the actor and critic gradient norms of each arm separately
                    if cfg.max_grad_norm is not None:
                        for seg in (grad[:, :Pa], grad[:, Pa:]):
                            norm = torch.linalg.vector_norm(seg, 2, dim=1)
                            seg.mul_(torch.clamp(cfg.max_grad_norm / (norm + 1e-6), max=1.0)[:, None])
                    # Adam (torch.optim.Adam's single-tensor math) with per-arm step and learning rate
                    step = self.adam_step + active.double()
                    bias_correction1 = 1 - b1 ** step.clamp(min=1)
                    bias_correction2 = 1 - b2 ** step.clamp(min=1)
                    step_size = (self.learning_rate / bias_correction1).float()[:, None]
                    bias_correction2_sqrt = bias_correction2.sqrt().float()[:, None]
                    m = torch.lerp(self.exp_avg, grad, 1 - b1)
                    v = torch.addcmul(self.exp_avg_sq * b2, grad, grad, value=1 - b2)
                    denom = v.sqrt() / bias_correction2_sqrt + _ADAM_EPS
                    p = self.flat + (-step_size * m) / denom
                    act = active[:, None]
                    self.exp_avg.copy_(torch.where(act, m, self.exp_avg))
                    self.exp_avg_sq.copy_(torch.where(act, v, self.exp_avg_sq))
                    self.flat.copy_(torch.where(act, p, self.flat))
                    self.adam_step.copy_(step)
                    self._loss_sums.add_(torch.stack([value_loss, surrogate_loss, -entropy], 1).detach().double())

        with torch.no_grad():
            # Per-arm normaliser update from the arm's whole rollout (EmpiricalNormalization.update)
            if cfg.obs_normalization:
                count_x = self._arm_n * T
                cnt = count_x.clamp(min=1).to(torch.float32)[:, None]
                for net in ("actor", "critic"):
                    x = self.st_obs[net]
                    mean_x = self._arm_sum_slots(x.sum(0)) / cnt
                    d = x - torch.cat([mean_x, mean_x.new_zeros(1, mean_x.shape[1])])[self._slot_arm]
                    var_x = self._arm_sum_slots((d * d).sum(0)) / cnt
                    nz = self.norm[net]
                    count = nz["count"] + count_x
                    rate = (count_x / count.clamp(min=1))[:, None]
                    delta_mean = mean_x - nz["mean"]
                    new_mean = nz["mean"] + rate * delta_mean
                    new_var = nz["var"] + rate * (var_x - nz["var"] + delta_mean * (mean_x - new_mean))
                    act = active[:, None]
                    nz["mean"].copy_(torch.where(act, new_mean, nz["mean"]))
                    nz["var"].copy_(torch.where(act, new_var, nz["var"]))
                    nz["std"].copy_(torch.where(act, new_var.sqrt(), nz["std"]))
                    nz["count"].copy_(count)
            self._step_t.zero_()

    def update(self) -> dict[int, dict[str, float]]:
        if self._host_step != self.num_steps:
            raise RuntimeError(f"update() after {self._host_step} of {self.num_steps} rollout steps")
        self._g_update()
        self._host_step = 0
        # The only host synchronisation of an iteration
        sums = (self._loss_sums / (self.cfg.num_learning_epochs * self.cfg.num_mini_batches)).cpu()
        lrs = self.learning_rate.cpu()
        out = {}
        for k in self.active_arms():
            out[k] = {
                "value": float(sums[k, 0]),
                "surrogate": float(sums[k, 1]),
                "entropy": float(sums[k, 2]),
                "learning_rate": float(lrs[k]),
            }
        return out

    # ----------------------------------------------------------------------------------------------
    # Inference

    @torch.no_grad()
    def act_inference(self, obs: TensorDict, arm: int) -> torch.Tensor:
        x = torch.cat([obs[g] for g in self._obs_groups["actor"]], dim=-1).to(self.device)
        k = torch.tensor([arm], device=self.device)
        P = self._pieces(self.flat.detach()[k])
        return self._mlp("actor", P, self._normalize("actor", x[None], k))[0]


__all__ = ["BatchedArmBank"]
