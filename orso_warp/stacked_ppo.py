"""rsl-rl 6.x PPO's update for K arms at once: one stacked computation per minibatch over every arm.

Per arm, as rsl-rl's ``PPO.update`` on its own learner: ``num_learning_epochs`` passes over
``num_mini_batches`` minibatches; the adaptive learning rate from the arm's own mean KL of each
minibatch; clipped surrogate and clipped value losses; actor and critic gradient norms clipped
separately; Adam (torch.optim.Adam's single-tensor math) with per-arm step counts and learning rates;
then the arm's observation normaliser updated from its whole rollout. Arms without slots are left
exactly as they were (every write is masked by ``storage.arm_active``). Under torchrun the gradient
and the KL means are averaged over ranks, as rsl-rl's multi-GPU PPO does (``distributed.py``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from orso_warp import distributed
from orso_warp.arms import PPOConfig
from orso_warp.compiled import compiled
from orso_warp.slot_storage import SlotRolloutStorage
from orso_warp.stacked_models import ENTROPY_CONST, StackedActorCritic, log_prob

ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8


class StackedPPO:
    """Optimizer state of K arms (Adam moments, step counts, learning rates) and the stacked update."""

    def __init__(self, models: StackedActorCritic, storage: SlotRolloutStorage, cfg: PPOConfig,
                 compile: bool = False, compile_mode: str = "default"):
        if cfg.schedule not in ("adaptive", "fixed"):
            raise ValueError(f"Unknown schedule {cfg.schedule!r}")
        self.models, self.storage, self.cfg = models, storage, cfg
        # One minibatch is ~250 small kernels (the losses, the KL, Adam, and their backward): at ~5 us each
        # that, not the matmuls, is the update's cost on a GPU. torch.compile fuses them (compiled.py).
        self._minibatch_loss = compiled(self.minibatch_loss, "StackedPPO.minibatch_loss", compile, compile_mode)
        self._optimizer_step = compiled(self.optimizer_step, "StackedPPO.optimizer_step", compile, compile_mode)
        K, P, dev = models.num_arms, models.num_params, models.device
        self.exp_avg = torch.zeros(K, P, device=dev)
        self.exp_avg_sq = torch.zeros(K, P, device=dev)
        self.adam_step = torch.zeros(K, dtype=torch.float64, device=dev)
        """(num_arms,) Adam step count (float64 like the Python float torch.optim.Adam computes with)."""
        self.learning_rate = torch.full((K,), float(cfg.learning_rate), dtype=torch.float64, device=dev)
        """(num_arms,) per-arm learning rate (float64 like rsl-rl's Python float)."""
        self.old_std = torch.ones(K, models.num_actions, device=dev)
        """(num_arms, num_actions) clamped std of each arm during the rollout (the KL's reference)."""
        self.loss_sums = torch.zeros(K, 3, dtype=torch.float64, device=dev)
        """(num_arms, 3) value loss, surrogate loss and entropy loss summed over the update's minibatches."""
        self.last_std = torch.ones(K, models.num_actions, device=dev)
        """(num_arms, num_actions) std of each arm in the update's last minibatch (rsl-rl's Model/mean_policy_std)."""
        self._perm = torch.zeros(K, storage.num_steps * storage.num_envs, dtype=torch.long, device=dev)
        self._arm_ids = torch.arange(K, device=dev)[:, None]

    def reset_arm(self, k: int) -> None:
        """An empty optimizer for arm k at the configured learning rate."""
        self.exp_avg[k].zero_()
        self.exp_avg_sq[k].zero_()
        self.adam_step[k] = 0.0
        self.learning_rate[k] = float(self.cfg.learning_rate)
        self.old_std[k].fill_(1.0)

    @staticmethod
    def _arm_mean(x: torch.Tensor, mask: torch.Tensor, in_arm: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """Per-arm mean (K,) of a per-row tensor (blocks, rows) of one minibatch, rows outside ``mask``
        excluded; ``in_arm`` (K, blocks): 1 where the block is the arm's; ``rows`` (K,): each arm's rows
        in that minibatch (at least 1)."""
        # a dense selection, not index_add: Inductor's CPU scatter into one arm miscompiles
        return (in_arm * (x * mask).sum(1)[None, :]).sum(1) / rows

    def _permutations(self, permutation_fn: Callable[[int, int], torch.Tensor] | None) -> None:
        """Each arm's permutation of its L_k samples (rsl-rl draws one and reuses it every epoch)."""
        st, K = self.storage, self.models.num_arms
        if permutation_fn is not None:  # test hook: the permutations a stock learner drew
            self._perm.zero_()
            for k in range(K):
                used = int(st.arm_used[k]) if bool(st.arm_active[k]) else 0
                if used:
                    self._perm[k, :used].copy_(permutation_fn(k, used))
            return
        L = self._perm.shape[1]
        keys = torch.rand(K, L, device=self._perm.device)
        pos = torch.arange(L, device=self._perm.device)
        keys.masked_fill_(pos[None] >= st.arm_used[:, None], 2.0)
        self._perm.copy_(keys.argsort(dim=1))

    def update(self, permutation_fn: Callable[[int, int], torch.Tensor] | None = None) -> None:
        """One PPO update of every active arm; losses summed into ``loss_sums`` (no host sync)."""
        cfg, m, st = self.cfg, self.models, self.storage
        nm, L = cfg.num_mini_batches, st.num_steps * st.num_envs
        arm = st.u_arm
        with torch.no_grad():
            self._permutations(permutation_fn)
            idx, mb_mask = st.minibatch_index(self._perm)
            arms = arm.repeat(nm)
            obs_a = st.obs["actor"].view(L, -1)[idx].flatten(0, 1)
            obs_c = obs_a if m.shared_obs else st.obs["critic"].view(L, -1)[idx].flatten(0, 1)
            mb_x = m.paired_input(m.normalize("actor", obs_a, arms).view(*idx.shape, -1),
                                  m.normalize("critic", obs_c, arms).view(*idx.shape, -1),
                                  one_set=st.one_weight_set)  # (padded and stacked once per update)
            mb_act, mb_mu = st.actions.view(L, -1)[idx], st.mu.view(L, -1)[idx]
            mb_v, mb_ret = st.values.view(L)[idx], st.returns.view(L)[idx]
            mb_adv, mb_logp = st.advantages.view(L)[idx], st.logp.view(L)[idx]
            old_std = self.old_std[arm][:, None]
            in_arm = (arm[None, :] == self._arm_ids).float()  # (K, blocks): the blocks of each arm
            arm_rows = st.arm_mb_size.clamp(min=1).float()  # (K, nm): each arm's rows per minibatch
            self.loss_sums.zero_()

        adaptive = cfg.desired_kl is not None and cfg.schedule == "adaptive"
        for epoch in range(cfg.num_learning_epochs):
            for i in range(nm):
                loss, losses, kl_mean = self._minibatch_loss(
                    m.flat, mb_x[i], mb_act[i], mb_mu[i], mb_v[i], mb_ret[i], mb_adv[i], mb_logp[i],
                    mb_mask[i], in_arm, arm_rows[:, i], old_std)
                (grad,) = torch.autograd.grad(loss, m.flat)
                distributed.average_(grad)  # every rank holds every arm with the same slots (split mode too)
                if adaptive:
                    distributed.average_(kl_mean)  # ranks keep one learning rate
                with torch.no_grad():
                    if epoch == cfg.num_learning_epochs - 1 and i == nm - 1:
                        self.last_std.copy_(m.arm_std(m.flat))
                    self._optimizer_step(grad, kl_mean)
                    self.loss_sums.add_(losses)

        if cfg.obs_normalization:
            m.update_normalizers(st, st.arm_active)
        with torch.no_grad():
            st.step.zero_()

    def minibatch_loss(self, flat: torch.Tensor, x: torch.Tensor, act: torch.Tensor,
                       mu_old: torch.Tensor, v_old: torch.Tensor, ret: torch.Tensor, adv: torch.Tensor,
                       logp_old: torch.Tensor, mask: torch.Tensor, in_arm: torch.Tensor, rows: torch.Tensor,
                       old_std: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One minibatch (every tensor (blocks, rows, ...), the observations ``x`` paired for
        ``StackedActorCritic.forward``; ``in_arm`` and ``rows`` as ``_arm_mean`` takes them): the loss summed
        over active arms (to differentiate w.r.t. ``flat``), the (K, 3) value, surrogate and entropy losses,
        and each arm's mean KL to its rollout policy (K,)."""
        cfg, m, st = self.cfg, self.models, self.storage
        P = m.pieces(flat.index_select(0, st.weight_rows(st.u_arm)))  # backward: one index_add
        mu, values = m.forward(P, x)
        std = m.std(P[m.std_name])[:, None]
        with torch.no_grad():  # the adaptive learning rate's KL, from each arm's own minibatch rows
            var_ratio = (old_std / std).pow(2)
            t1 = ((mu_old - mu) / std).pow(2)
            kl = (0.5 * (var_ratio + t1 - 1 - var_ratio.log())).sum(-1)
            kl_mean = self._arm_mean(kl, mask, in_arm, rows)
        ratio = torch.exp(log_prob(act, mu, std) - logp_old)
        surrogate = -adv * ratio
        surrogate_clipped = -adv * torch.clamp(ratio, 1.0 - cfg.clip_param, 1.0 + cfg.clip_param)
        surrogate_loss = self._arm_mean(torch.max(surrogate, surrogate_clipped), mask, in_arm, rows)
        value_clipped = v_old + (values - v_old).clamp(-cfg.clip_param, cfg.clip_param)
        value_losses = (values - ret).pow(2)
        value_losses_clipped = (value_clipped - ret).pow(2)
        value_loss = self._arm_mean(torch.max(value_losses, value_losses_clipped), mask, in_arm, rows)
        entropy = (ENTROPY_CONST + m.arm_std(flat).log()).sum(-1)
        loss = surrogate_loss + cfg.value_loss_coef * value_loss - cfg.entropy_coef * entropy
        losses = torch.stack([value_loss, surrogate_loss, -entropy], 1).detach().double()
        return (loss * st.arm_active).sum(), losses, kl_mean

    def optimizer_step(self, grad: torch.Tensor, kl_mean: torch.Tensor) -> None:
        """rsl-rl's adaptive learning rate from each arm's mean KL, then the clipped, masked Adam step."""
        cfg, active, lr = self.cfg, self.storage.arm_active, self.learning_rate
        if cfg.desired_kl is not None and cfg.schedule == "adaptive":
            hi = active & (kl_mean > cfg.desired_kl * 2.0)
            lo = active & (kl_mean < cfg.desired_kl / 2.0) & (kl_mean > 0.0)
            new = torch.where(hi, (lr / 1.5).clamp(min=1e-5), lr)
            lr.copy_(torch.where(lo, (lr * 1.5).clamp(max=1e-2), new))
        self._clip_and_step(grad, *ADAM_BETAS)

    def _clip_and_step(self, grad: torch.Tensor, b1: float, b2: float) -> None:
        """Clip the actor and critic gradient norms of each arm separately, then one masked Adam step."""
        cfg, m, active = self.cfg, self.models, self.storage.arm_active
        if cfg.max_grad_norm is not None:  # each row's two regions, the actor's and the critic's, at once
            nets = grad.view(grad.shape[0], 2, m.region_size)
            norm = torch.linalg.vector_norm(nets, 2, dim=2, keepdim=True)
            nets.mul_(torch.clamp(cfg.max_grad_norm / (norm + 1e-6), max=1.0))
        step = self.adam_step + active.double()
        bias_correction1 = 1 - b1 ** step.clamp(min=1)
        bias_correction2 = 1 - b2 ** step.clamp(min=1)
        step_size = (self.learning_rate / bias_correction1).float()[:, None]
        bias_correction2_sqrt = bias_correction2.sqrt().float()[:, None]
        mo = torch.lerp(self.exp_avg, grad, 1 - b1)
        v = torch.addcmul(self.exp_avg_sq * b2, grad, grad, value=1 - b2)
        denom = v.sqrt() / bias_correction2_sqrt + ADAM_EPS
        p = m.flat + (-step_size * mo) / denom
        act = active[:, None]
        self.exp_avg.copy_(torch.where(act, mo, self.exp_avg))
        self.exp_avg_sq.copy_(torch.where(act, v, self.exp_avg_sq))
        m.flat.copy_(torch.where(act, p, m.flat))
        self.adam_step.copy_(step)


__all__ = ["ADAM_BETAS", "ADAM_EPS", "StackedPPO"]
