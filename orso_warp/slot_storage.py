"""Rollout storage of K arms in slot layout, the block layout of the batched passes, GAE and minibatches.

Buffers are (num_steps, num_envs, ...) in env-slot order, so an allocation change between selection
steps rewrites only index buffers, never shapes (captured CUDA graphs stay valid). Slots and minibatch
samples are laid out in fixed-size *blocks*, each belonging to one arm; the block counts are padded to
a static maximum, or exact where every arm holds whole groups of slots (``slot_group``: split mode).
Per arm, as rsl-rl 6.x's ``RolloutStorage`` and ``PPO.compute_returns``: GAE over the arm's slots,
advantages normalised over the arm's whole rollout (std with Bessel correction), one permutation of all
``L = n*T`` samples reused by every epoch, minibatch i = positions ``[i*L // nm, (i+1)*L // nm)`` of it.
"""

from __future__ import annotations

import math

import torch

BLOCKS_PER_ARM = 4
"""Blocks per arm of the block layout: rows per block ~ num_envs / (blocks x K), the shape of every batched
matmul. ``experiments/bench_train.py --blocks-per-arm`` times other values."""


def _block_layout(group: int | None, target: int, exact_rows: int, padded_count: int) -> tuple[int, int]:
    """(rows per block, blocks) of a block layout: blocks of ``target`` rows, ``padded_count`` of them (each
    arm's rows rounded up to whole blocks, the padding that covers every allocation); or, where every arm's
    rows are a whole number of ``group`` rows, blocks of the largest divisor of ``group`` up to ``target`` rows,
    ``exact_rows`` / that of them, no padding, if that is no more blocks."""
    if group is None:
        return target, padded_count
    rows = max(d for d in range(1, min(group, target) + 1) if group % d == 0)
    return (rows, exact_rows // rows) if exact_rows // rows <= padded_count else (target, padded_count)


class SlotRolloutStorage:
    """Rollout buffers (``obs``, ``actions``, ``rewards``, ... (num_steps, num_envs, ...)) and block indices."""

    def __init__(self, num_arms: int, num_envs: int, num_steps: int, obs_dim: dict[str, int], shared_obs: bool,
                 num_actions: int, num_mini_batches: int, device: torch.device,
                 blocks_per_arm: int | None = None, max_active_arms: int | None = None,
                 slot_group: int | None = None):
        K, N, T, A, nm = num_arms, num_envs, num_steps, num_actions, num_mini_batches
        m = K if max_active_arms is None else max(1, min(K, max_active_arms))
        self.max_active_arms = m
        """At most this many arms hold slots at once (ORSO's single mode: 1); it sizes the padding."""
        self.num_arms, self.num_envs, self.num_steps, self.num_mini_batches = K, N, T, nm
        self.device = dev = device
        z = lambda *shape: torch.zeros(*shape, device=dev)  # noqa: E731
        self.obs = {"actor": z(T, N, obs_dim["actor"])}
        self.obs["critic"] = self.obs["actor"] if shared_obs else z(T, N, obs_dim["critic"])
        self.actions, self.mu = z(T, N, A), z(T, N, A)
        """Actions taken and the actor's mean at that step."""
        self.rewards, self.dones, self.values, self.logp = z(T, N), z(T, N), z(T, N), z(T, N)
        self.returns, self.advantages = z(T, N), z(T, N)
        self.step = torch.zeros(1, dtype=torch.long, device=dev)
        """The cursor (a device tensor: graph replays advance it)."""

        # Block layout: static block counts, contents rewritten by set_allocation. Each of the m arms with
        # slots rounds its rows up to whole blocks, and sum_k ceil(x_k) <= ceil(sum_k x_k) + m - 1, so m - 1
        # blocks of padding cover every allocation (none when one arm holds the batch: padded rows are
        # computed and masked, so each one is wasted work in every pass). Where every arm holds whole groups
        # of ``slot_group`` slots (ORSO's split mode: its blocks of worlds), blocks that divide a group need
        # no padding: split K = 16 at 4096 worlds computes 64 blocks a pass instead of 79.
        if slot_group is not None and not (0 < slot_group <= N and N % slot_group == 0):
            raise ValueError(f"slot_group {slot_group} does not divide num_envs {N}")
        self.slot_group = slot_group
        """Every allocation gives each arm a whole number of groups of this many slots (None: any number)."""
        bpa = max(1, blocks_per_arm or BLOCKS_PER_ARM)  # read here, so bench_train can set the module's value
        target = max(1, math.ceil(N / (bpa * K)))
        self.rollout_block, self.num_rollout_blocks = _block_layout(slot_group, target, N,
                                                                    math.ceil(N / target) + m - 1)
        mb_max = math.ceil(T * N / nm)  # the largest minibatch: one arm holding every slot
        target = max(1, math.ceil(mb_max / (bpa * K)))
        # the m arms' largest minibatches, ceil(T * n_k / nm) rows each, sum to at most mb_max + m - 1 rows;
        # with whole groups of slots and T x slot_group a multiple of nm, each is a whole number of those
        mb_group = slot_group * T // nm if slot_group is not None and slot_group * T % nm == 0 else None
        self.update_block, self.num_update_blocks = _block_layout(mb_group, target, mb_max,
                                                                  math.ceil((mb_max + m - 1) / target) + m - 1)
        nbr, br, nbu, bu = self.num_rollout_blocks, self.rollout_block, self.num_update_blocks, self.update_block
        li = dict(dtype=torch.long, device=dev)
        self.r_arm = torch.zeros(nbr, **li)
        """(rollout blocks,) arm of each block of slots."""
        self.r_slot = torch.zeros(nbr, br, **li)
        """(rollout blocks, rows) slot of each row."""
        self.slot_pos = torch.zeros(N, **li)
        """(num_envs,) flat (block, row) position of each slot."""
        self.slot_arm = torch.full((N,), K, **li)
        """(num_envs,) arm of each slot; num_arms for none."""
        self.slot_arm_c = torch.zeros(N, **li)
        self.owned = torch.zeros(N, device=dev)
        """(num_envs,) 1.0 where an arm owns the slot."""
        self.u_arm = torch.zeros(nbu, **li)
        """(update blocks,) arm of each block of minibatch rows."""
        self.u_pos = torch.zeros(nbu, bu, **li)
        self.u_mask = torch.zeros(nbu, bu, device=dev)
        self.arm_n = torch.zeros(K, **li)
        """(num_arms,) slots of each arm."""
        self.arm_start = torch.zeros(K, **li)
        self.arm_mb_lo = torch.zeros(K, nm, **li)
        """(num_arms, num_mini_batches) first permutation position of each minibatch of each arm."""
        self.arm_mb_size = torch.zeros(K, nm, **li)
        """(num_arms, num_mini_batches) rows of each minibatch of each arm (L // nm or L // nm + 1)."""
        self.arm_used = torch.zeros(K, **li)
        """(num_arms,) samples of each arm's rollout, L = n * T."""
        self.arm_active = torch.zeros(K, dtype=torch.bool, device=dev)
        self.one_arm = torch.zeros(1, **li)
        """(1,) the arm holding slots when at most one does (``max_active_arms == 1``), else 0."""

    def set_allocation(self, slices: list[slice | None]) -> None:
        """Rewrite the index buffers for arm k owning ``slices[k]`` (host-side, then copied in place)."""
        K, N, T, nm = self.num_arms, self.num_envs, self.num_steps, self.num_mini_batches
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
        holders = sum(sl is not None for sl in slices)
        if holders > self.max_active_arms:
            raise ValueError(f"{holders} arms hold slots, but this storage was built for at most "
                             f"{self.max_active_arms} at once (max_active_arms)")
        rb = ub = 0
        for k, sl in enumerate(slices):
            if sl is None:
                continue
            start, n = sl.start or 0, sl.stop - (sl.start or 0)
            if n <= 0 or sl.stop > N or (sl.step or 1) != 1:
                raise ValueError(f"arm {k}: bad slice {sl}")
            if (slot_arm[start : sl.stop] != K).any():
                raise ValueError(f"arm {k}: slice {sl} overlaps another arm")
            if self.slot_group is not None and n % self.slot_group:
                raise ValueError(f"arm {k}: {n} slots are not whole groups of {self.slot_group} (slot_group)")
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
            (self.r_arm, r_arm), (self.r_slot, r_slot), (self.slot_pos, slot_pos), (self.slot_arm, slot_arm),
            (self.slot_arm_c, slot_arm.clamp(max=K - 1)), (self.owned, (slot_arm < K).float()),
            (self.u_arm, u_arm), (self.u_pos, u_pos), (self.u_mask, u_mask), (self.arm_n, arm_n),
            (self.arm_start, arm_start), (self.arm_mb_lo, mb_lo), (self.arm_mb_size, mb_size),
            (self.arm_used, arm_n * T), (self.arm_active, arm_n > 0),
            (self.one_arm, (arm_n > 0).long().argmax().view(1)),
        ):  # fmt: skip
            dst.copy_(src)

    @property
    def one_weight_set(self) -> bool:
        """Whether one arm holds every slot (``max_active_arms`` 1): every block then uses that arm's weights."""
        return self.max_active_arms == 1

    def weight_rows(self, block_arm: torch.Tensor) -> torch.Tensor:
        """Which rows of the stacked parameters the blocks' weights come from: each block's arm
        (``block_arm``, ``r_arm`` or ``u_arm``), or, with ``one_weight_set``, that arm's row once: the forward
        pass then runs every block's rows as one matrix per net (``StackedActorCritic.forward``), the unused
        blocks' rows masked as before."""
        return self.one_arm if self.one_weight_set else block_arm

    def arm_sum_slots(self, x: torch.Tensor) -> torch.Tensor:
        """Per-arm sum (K, ...) of a per-slot tensor (N, ...)."""
        out = torch.zeros(self.num_arms + 1, *x.shape[1:], dtype=x.dtype, device=self.device)
        return out.index_add(0, self.slot_arm, x)[: self.num_arms]

    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float) -> None:
        """GAE returns, then advantages normalised per arm over its whole rollout (like rsl-rl per learner)."""
        T = self.num_steps
        advantage = torch.zeros_like(last_values)
        for step in reversed(range(T)):
            next_values = last_values if step == T - 1 else self.values[step + 1]
            next_is_not_terminal = 1.0 - self.dones[step]
            delta = self.rewards[step] + next_is_not_terminal * gamma * next_values - self.values[step]
            advantage = delta + next_is_not_terminal * gamma * lam * advantage
            self.returns[step] = advantage + self.values[step]
        adv = self.returns - self.values
        cnt = (self.arm_n * T).to(adv.dtype)
        mean = self.arm_sum_slots(adv.sum(0)) / cnt.clamp(min=1)
        d = adv - torch.cat([mean, mean.new_zeros(1)])[self.slot_arm]
        var = self.arm_sum_slots((d * d).sum(0)) / (cnt - 1).clamp(min=1)
        std = torch.cat([var.sqrt(), var.new_ones(1)])[self.slot_arm]
        self.advantages.copy_(d / (std + 1e-8))

    def minibatch_index(self, perm: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Sample index into the flat (T*N) storage and row mask, both (nm, update blocks, rows), of every
        minibatch; ``perm`` (num_arms, T*N): each arm's permutation of its first L_k positions."""
        N, L = self.num_envs, self.num_steps * self.num_envs
        arm = self.u_arm
        n, start = self.arm_n[arm][:, None], self.arm_start[arm][:, None]
        lo, size = self.arm_mb_lo[arm].t()[:, :, None], self.arm_mb_size[arm].t()[:, :, None]  # (nm, blocks, 1)
        mask = self.u_mask.bool() & (self.u_pos < size)  # minibatch i of arm k: positions [lo_ki, lo_ki + size_ki)
        q = torch.where(mask, lo + self.u_pos, 0)
        loc = perm.view(-1)[arm[:, None] * L + q]
        idx = (loc // n.clamp(min=1)) * N + start + loc % n.clamp(min=1)
        return torch.where(mask, idx, 0), mask.float()


__all__ = ["BLOCKS_PER_ARM", "SlotRolloutStorage"]
