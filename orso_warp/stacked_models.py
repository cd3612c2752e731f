"""K rsl-rl actor-critics as stacked tensors: one flat parameter row per arm, one normaliser per arm.

Every arm's actor and critic parameters live in one flat tensor ``flat`` (num_arms, num_params), in
rsl-rl's parameter order (actor then critic; Linear weights stored transposed, (in, out), for
``bmm``). A row is two regions of one layout: the actor's, then the critic's, each critic parameter at
its actor twin's offset (their MLPs have the same hidden sizes), so one view gives both nets' weights of a
layer as a (2, in, out) pair. A forward pass gathers one row per *block* of samples (every block belongs
to one arm) and runs one ``bmm`` per layer over all blocks and both nets at once; where one arm owns
every block (ORSO's single mode, one learner), one row for all of them and a ``bmm`` over the two
nets, each matrix every block's rows. Half the kernels of a net at a time: the update's matmuls and
activations are memory-bound and short (~10 us each on an H200), so their count is much of its cost.

The stored layout is padded for the GPU's matmul kernels: each piece starts at a multiple of
``ALIGN`` floats (so does each arm's row), and a Linear layer is stored (in, out) with both sizes
rounded up to a multiple of ``DIM_PAD`` (67 observations -> 72 rows, 21 actions -> 24 columns), the
extra rows and columns zero. With an odd row length (136491 parameters for the humanoid), 67
observations and 21 actions, cuBLAS could use only its unaligned kernels for many of the update's
matmuls; aligned, the compiled humanoid update went from 16.7 to 12.4 ms on an H200
(docs/benchmarks.md, 2026-12-21). The padding is never a parameter of the model: inputs are padded with
zeros and outputs cut back, so its gradient is exactly zero and Adam leaves it at zero
(``real_mask`` marks the parameters). The models are rsl-rl 6.x ``MLPModel`` actor and critic with
a ``GaussianDistribution`` (scalar std parameter clamped to [1e-6, 1e6]) and ``EmpiricalNormalization``
(eps 1e-2); conversion to and from those modules keeps checkpoints in rsl-rl's own format.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
from rsl_rl.models import MLPModel
from rsl_rl.utils import resolve_nn_activation
from tensordict import TensorDict

from orso_warp import distributed
from orso_warp.arms import PPOConfig

if TYPE_CHECKING:
    from orso_warp.slot_storage import SlotRolloutStorage

LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
ENTROPY_CONST = 0.5 + 0.5 * math.log(2 * math.pi)
NORM_EPS = 1e-2  # EmpiricalNormalization's default, as MLPModel builds it
STD_RANGE = (1e-6, 1e6)  # GaussianDistribution's default clamp
ALIGN = 32
"""Every stored piece (and every arm's row) starts at a multiple of this many floats (128 bytes)."""
DIM_PAD = 8
"""Linear layers are stored with their input and output sizes rounded up to a multiple of this."""
SPLIT_MATRICES = 32
"""``forward`` with gradients on cuts each matrix's rows into chunks until a layer's batched matmul has this
many matrices, where it has fewer than half as many. cuBLAS's batched matmul does not split a long
contraction, so the weight gradient of one arm's pair (2 matrices over a minibatch's 24576 rows) ran on a
few of the card's 132 SMs: ~240 us a layer on an H100 in TF32, 22-41 us as 16 chunks each, summed; 16
matrices of 3072 rows (split K = 8) gain nothing from chunks (``experiments/bench_weight_grad.py``,
docs/benchmarks.md)."""
SPLIT_MIN_ROWS = 1024
"""No chunk of fewer rows than this (small minibatches keep one matmul per matrix)."""


def _round_up(n: int, m: int) -> int:
    return -(-n // m) * m


def stored_shape(name: str, shape: tuple[int, ...]) -> tuple[int, ...]:
    """How a parameter of rsl-rl shape ``shape`` is stored: a Linear weight (out, in) as (in', out'), a
    bias (out,) as (out',), both sizes rounded up to DIM_PAD; anything else as it is."""
    if name.endswith("weight") and len(shape) == 2:
        return _round_up(shape[1], DIM_PAD), _round_up(shape[0], DIM_PAD)
    if name.endswith("bias"):
        return (_round_up(shape[0], DIM_PAD),)
    return shape


def affine(h: torch.Tensor, w: torch.Tensor, b: torch.Tensor, n: int, s: int) -> torch.Tensor:
    """One layer's ``h @ w + b`` over n matrices of s row chunks each: h (n * s, rows, in'), w (n * s, in', out')
    in the layer's dtype, b (n, 1, out') in fp32, broadcast over each matrix's chunks; the result in fp32.

    A ``bmm``, then the bias: compiled, Inductor fuses the add into the activation's kernel (``add_elu`` kernels
    in the update's profile at a6a69b7, docs/benchmarks.md), where ``baddbmm`` would first copy the bias into its
    whole output, one more pass over the layer's largest tensor. A bf16 product gets the fp32 bias in fp32, as
    ``baddbmm``'s epilogue adds it: the bf16 product plus a bias rounded to bf16, rounded again, moved a compiled
    bf16 learner's weights 0.12 of their movement away from an fp32 learner's, beyond a 10% higher learning
    rate's 0.11 (0.07 with ``baddbmm``, 0.09 this way; H100, docs/benchmarks.md)."""
    out = w.shape[-1]
    p = torch.bmm(h, w).view(n, s, -1, out)
    return ((p if p.dtype == b.dtype else p.to(b.dtype)) + b.unsqueeze(1)).view(n * s, -1, out)


def log_prob(a: torch.Tensor, mu: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """torch.distributions.Normal.log_prob summed over the last dim."""
    return (-((a - mu) ** 2) / (2 * std**2) - std.log() - LOG_SQRT_2PI).sum(-1)


class StackedActorCritic:
    """The parameters (``flat``) and normaliser buffers (``norm``) of K actor-critics, and their batched forward."""

    def __init__(self, num_arms: int, obs: TensorDict, num_actions: int, cfg: PPOConfig, device: torch.device,
                 hidden_dtype: torch.dtype = torch.float32):
        self.num_arms = K = num_arms
        self.hidden_dtype = hidden_dtype
        """dtype of the hidden layers' matmuls (bfloat16 for ``learner_precision="bf16"``, whose bias adds and
        activations run in fp32); the output layers (the actor's mean, the value), the parameters and
        everything after are fp32."""
        self.num_actions = num_actions
        self.cfg = cfg
        self.device = dev = device
        rcfg = cfg.rsl_rl_cfg()
        self.obs_groups = {"actor": rcfg["obs_groups"]["actor"], "critic": rcfg["obs_groups"]["critic"]}
        self.shared_obs = self.obs_groups["actor"] == self.obs_groups["critic"]
        self.obs_template = obs[:1].clone().to(dev)
        self._act = resolve_nn_activation(cfg.activation)

        models = [self.new_models() for _ in range(K)]  # rsl-rl's own initialisation, K draws in arm order
        # The actor and the critic are MLPs of the same depth (PPOConfig gives both its hidden sizes): each of
        # the critic's parameters has an actor twin of its name, and both are stored with the larger stored
        # shape of the two (the critic's 1 output padded to the actor's 24 columns; the zero padding computes
        # nothing), so a forward pass runs both nets as one batched matmul per layer (``forward``).
        actor0, critic0 = (dict(m.named_parameters()) for m in models[0])
        self.stored: dict[str, tuple[int, ...]] = {n: stored_shape(n, tuple(p.shape)) for n, p in actor0.items()}
        """Stored shape of each parameter name (the same for the actor's and the critic's)."""
        for name, p in critic0.items():
            twin = self.stored.get(name)
            own = stored_shape(name, tuple(p.shape))
            if twin is None or len(twin) != len(own):
                raise ValueError(f"critic parameter {name} {tuple(p.shape)} has no actor twin: the stacked models "
                                 "need an actor and a critic MLP of the same depth")
            self.stored[name] = tuple(max(a, b) for a, b in zip(twin, own))
        region: dict[str, int] = {}
        """Offset of each parameter name inside a net's region of the row."""
        off = 0
        self._chunks: list[int] = []
        """A region as consecutive chunks: each piece, then the gap to the next aligned offset."""
        for name in actor0:
            size = math.prod(self.stored[name])
            region[name] = off
            gap = _round_up(off + size, ALIGN) - off - size
            self._chunks += [size, gap]
            off += size + gap
        self.region_size = off
        """Floats per net: a row is the actor's region, then the critic's at the same offsets."""
        self.num_params = 2 * off
        self.layout: list[tuple[str, str, tuple[int, ...], int, int]] = [
            (net, name, tuple(p.shape), base + region[name], math.prod(self.stored[name]))
            for net, base, params in (("actor", 0, actor0), ("critic", off, critic0)) for name, p in params.items()]
        """(net, parameter name, rsl-rl shape, offset, stored size) of every parameter, in rsl-rl's order."""
        self._linear = [n for n in actor0 if n.startswith("mlp.") and len(self.stored[n]) == 2]
        """The Linear layers' weight names, input to output (both nets')."""
        self.std_name, self.std_offset = "distribution.std_param", region["distribution.std_param"]
        self.in_width = self.stored[self._linear[0]][0]
        """Stored input width of the first layer (observations padded with zeros to it)."""

        # Written in place only: captured CUDA graphs hold these addresses.
        self.flat = torch.zeros(K, self.num_params, device=dev, requires_grad=True)
        """(num_arms, num_params) actor+critic parameters of every arm (padding zero, module docstring)."""
        self.real_mask = torch.zeros(self.num_params, dtype=torch.bool, device=dev)
        """(num_params,) True where ``flat`` holds a parameter of the rsl-rl models, False on padding."""
        for _, name, shape, off, size in self.layout:
            self.real_mask[off : off + size] = self.to_flat(name, torch.ones(shape, device=dev)).bool()
        D = {net: sum(obs[g].shape[-1] for g in self.obs_groups[net]) for net in ("actor", "critic")}
        self.obs_dim = D
        self.norm = {
            net: {"mean": torch.zeros(K, D[net], device=dev), "var": torch.ones(K, D[net], device=dev),
                  "std": torch.ones(K, D[net], device=dev), "count": torch.zeros(K, dtype=torch.long, device=dev)}
            for net in ("actor", "critic")
        }
        """Per-arm EmpiricalNormalization buffers ((num_arms, obs_dim); count (num_arms,))."""
        for k, (actor, critic) in enumerate(models):
            self.import_models(k, actor, critic)

    # -- rsl-rl modules ------------------------------------------------------------------------------
    def new_models(self) -> tuple[MLPModel, MLPModel]:
        """Fresh rsl-rl actor and critic exactly as PPO.construct_algorithm builds them."""
        rcfg = self.cfg.rsl_rl_cfg()
        kw = {k: v for k, v in rcfg["actor"].items() if k != "class_name"}
        actor = MLPModel(self.obs_template, self.obs_groups, "actor", self.num_actions, **kw)
        kw = {k: v for k, v in rcfg["critic"].items() if k != "class_name"}
        critic = MLPModel(self.obs_template, self.obs_groups, "critic", 1, **kw)
        return actor.to(self.device), critic.to(self.device)

    def blank_models(self) -> tuple[MLPModel, MLPModel]:
        """rsl-rl modules to copy weights into or out of, built without drawing from the global RNG:
        saving or loading a checkpoint must not shift the training's random stream (``--resume``
        replays it from the saved RNG state)."""
        devices = [self.device] if self.device.type == "cuda" else []
        with torch.random.fork_rng(devices=devices):
            return self.new_models()

    def to_flat(self, name: str, t: torch.Tensor) -> torch.Tensor:
        """An rsl-rl parameter (or its Adam moment) as its stored flat segment (padding zero)."""
        shape = tuple(t.shape)
        stored = self.stored[name]
        if stored == shape and not (name.endswith("weight") and t.dim() == 2):
            return t.reshape(-1)
        out = t.new_zeros(stored)
        if t.dim() == 2:  # a Linear weight (out, in), stored transposed
            out[: shape[1], : shape[0]] = t.t()
        else:
            out[: shape[0]] = t
        return out.reshape(-1)

    def from_flat(self, name: str, shape: tuple[int, ...], seg: torch.Tensor) -> torch.Tensor:
        """Inverse of ``to_flat``: a tensor of its own (a view would alias the stacked storage, and
        ``torch.save`` of a view writes the whole storage it belongs to)."""
        stored = self.stored[name]
        if name.endswith("weight") and len(shape) == 2:
            w = seg.reshape(stored)[: shape[1], : shape[0]]
            return w.t().clone(memory_format=torch.contiguous_format)
        if name.endswith("bias"):
            return seg[: shape[0]].clone()
        return seg.reshape(shape).clone()

    @torch.no_grad()
    def import_models(self, k: int, actor: MLPModel, critic: MLPModel) -> None:
        """Copy arm k's parameters and normaliser buffers from rsl-rl models."""
        params = {("actor", n): p for n, p in actor.named_parameters()}
        params.update({("critic", n): p for n, p in critic.named_parameters()})
        for net, name, _, off, size in self.layout:
            self.flat[k, off : off + size].copy_(self.to_flat(name, params[(net, name)].detach()))
        for net, model in (("actor", actor), ("critic", critic)):
            if self.cfg.obs_normalization:
                nz = model.obs_normalizer
                self.norm[net]["mean"][k].copy_(nz._mean[0])
                self.norm[net]["var"][k].copy_(nz._var[0])
                self.norm[net]["std"][k].copy_(nz._std[0])
                self.norm[net]["count"][k].copy_(nz.count)

    @torch.no_grad()
    def export_models(self, k: int) -> tuple[MLPModel, MLPModel]:
        """rsl-rl actor and critic holding arm k's parameters and normaliser."""
        actor, critic = self.blank_models()
        models = {"actor": actor, "critic": critic}
        sds = {net: m.state_dict() for net, m in models.items()}
        for net, name, shape, off, size in self.layout:
            sds[net][name] = self.from_flat(name, shape, self.flat[k, off : off + size].detach())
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

    @torch.no_grad()
    def reset_arm(self, k: int) -> None:
        """Fresh rsl-rl weights and normaliser in row k (in place)."""
        actor, critic = self.new_models()
        self.import_models(k, actor, critic)
        if not self.cfg.obs_normalization:  # import_models copies the normaliser only when it is used
            for nz in self.norm.values():
                nz["mean"][k].zero_()
                nz["var"][k].fill_(1.0)
                nz["std"][k].fill_(1.0)
                nz["count"][k].zero_()

    # -- batched forward -------------------------------------------------------------------------------
    def pieces(self, F: torch.Tensor) -> dict[str, torch.Tensor]:
        """Split block-gathered parameters (blocks, num_params) into named views of both nets at once, the
        net second (stored shapes: weights (blocks, 2, in', out'), biases (blocks, 2, 1, out')); the std
        parameter (blocks, A) is the actor's alone. One split of the (blocks, 2, region) view, so its
        backward is one kernel."""
        out = {}
        pairs = F.view(F.shape[0], 2, self.region_size).split(self._chunks, dim=2)[::2]
        for name, piece in zip(self.stored, pairs):
            stored = self.stored[name]
            if name == self.std_name:
                out[name] = piece[:, 0, : self.num_actions]
            elif len(stored) == 2:
                out[name] = piece.view(-1, 2, *stored)
            else:
                out[name] = piece.view(-1, 2, 1, stored[0])
        return out

    def pad_input(self, x: torch.Tensor) -> torch.Tensor:
        """Observations (..., D) with the zero columns of the stored input width appended."""
        pad = self.in_width - x.shape[-1]
        return torch.nn.functional.pad(x, (0, pad)) if pad else x

    @staticmethod
    def one_set(P: dict[str, torch.Tensor]) -> bool:
        """Whether ``P`` holds one weight set for every block (``StackedActorCritic.pieces`` of one row)."""
        return next(iter(P.values())).shape[0] == 1

    def paired_input(self, xa: torch.Tensor, xc: torch.Tensor, one_set: bool) -> torch.Tensor:
        """Actor and critic inputs (..., blocks, rows, D), padded and stacked as ``forward`` takes them:
        (..., 2, blocks, rows, in') for one weight set, else (..., blocks, 2, rows, in')."""
        return torch.stack([self.pad_input(xa), self.pad_input(xc)], dim=-4 if one_set else -3)

    @staticmethod
    def row_splits(num_matrices: int, rows: int) -> int:
        """Into how many row chunks ``forward`` cuts each matrix of a layer's batched matmul when a backward
        follows (``SPLIT_MATRICES``). 1 when the batch has enough matrices or too few rows for chunks of
        ``SPLIT_MIN_ROWS``; otherwise a power of two."""
        if num_matrices >= SPLIT_MATRICES // 2:
            return 1
        s = 1 << ((SPLIT_MATRICES // num_matrices).bit_length() - 1)  # (a power of two)
        while s > 1 and (rows % s or rows // s < SPLIT_MIN_ROWS):
            s //= 2
        return s

    def forward(self, P: dict[str, torch.Tensor], x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Actor mean (blocks, rows, A) and critic value (blocks, rows) from the paired input ``x``
        (``paired_input``) with per-block weights ``P``: both nets as one batched matmul per layer, over
        2 x blocks matrices, or over 2 (every block's rows at once) where one weight set serves every block.
        Where gradients are on, each matrix's rows are cut into ``row_splits`` chunks, every chunk with its
        own copy of the weights, so the backward's weight gradients are that many matmuls summed (the same
        gradient, summed in another order)."""
        one_set = self.one_set(P)
        shape = x.shape  # (2, blocks, rows, in') or (blocks, 2, rows, in')
        h = x.reshape(2, -1, shape[-1]) if one_set else x.reshape(-1, shape[-2], shape[-1])
        n, rows = h.shape[0], h.shape[1]
        s = self.row_splits(n, rows) if torch.is_grad_enabled() else 1
        h = h.reshape(n * s, rows // s, shape[-1])
        for i, wname in enumerate(self._linear):
            w, b = P[wname], P[f"{wname[:-6]}bias"]
            w, b = (w[0], b[0]) if one_set else (w.flatten(0, 1), b.flatten(0, 1))
            hidden = i < len(self._linear) - 1
            # (bf16: the output layer reads the last hidden layer in fp32, so the mean and the value are not
            # rounded to bf16's 8 bits: 2^-8 of a mean of 1 is a KL of ~1.5e-2 over the humanoid's 21 actions at a
            # std of 0.1, beyond the adaptive learning rate's target of 1e-2)
            dt = self.hidden_dtype if hidden else torch.float32
            if dt != h.dtype or dt != w.dtype:  # (skipped for fp32: a no-op ``to`` is still a dispatched op)
                h, w = h.to(dt), w.to(dt)
            if s > 1:  # (n, in', out') -> (n * s, in', out'): one copy forward, one sum over the s chunks backward
                w = w.unsqueeze(1).expand(n, s, *w.shape[1:]).reshape(n * s, *w.shape[1:])
            h = affine(h, w, b, n, s)
            if hidden:
                h = self._act(h)
        h = h.view(*shape[:-1], h.shape[-1])
        mu, v = (h[0], h[1]) if one_set else (h[:, 0], h[:, 1])
        return mu[..., : self.num_actions], v[..., 0]

    def normalize(self, net: str, x: torch.Tensor, arm: torch.Tensor) -> torch.Tensor:
        """Per-arm empirical normalisation of (blocks, rows, D) with each block's arm ``arm`` (blocks,)."""
        if not self.cfg.obs_normalization:
            return x
        nz = self.norm[net]
        return (x - nz["mean"][arm][:, None]) / (nz["std"][arm][:, None] + NORM_EPS)

    @staticmethod
    def std(P: torch.Tensor) -> torch.Tensor:
        """Clamped std (..., A) from the std parameter piece."""
        return P.clamp(STD_RANGE[0], STD_RANGE[1])

    def arm_std(self, flat: torch.Tensor) -> torch.Tensor:
        """(num_arms, num_actions) clamped std of every arm."""
        return self.std(flat[:, self.std_offset : self.std_offset + self.num_actions])

    @torch.no_grad()
    def update_normalizers(self, storage: SlotRolloutStorage, active: torch.Tensor) -> None:
        """EmpiricalNormalization.update of every active arm from its whole rollout in ``storage``."""
        count_x = storage.arm_n * storage.num_steps
        cnt = count_x.clamp(min=1).to(torch.float32)[:, None]
        for net in ("actor", "critic"):
            x = storage.obs[net]
            mean_x = storage.arm_sum_slots(x.sum(0)) / cnt
            d = x - torch.cat([mean_x, mean_x.new_zeros(1, mean_x.shape[1])])[storage.slot_arm]
            var_x = storage.arm_sum_slots((d * d).sum(0)) / cnt
            n_x, mean_x, var_x = distributed.merge_moments(count_x, mean_x, var_x)  # every rank's rollout
            nz = self.norm[net]
            count = nz["count"] + n_x
            rate = (n_x / count.clamp(min=1))[:, None]
            delta_mean = mean_x - nz["mean"]
            new_mean = nz["mean"] + rate * delta_mean
            new_var = nz["var"] + rate * (var_x - nz["var"] + delta_mean * (mean_x - new_mean))
            act = active[:, None]
            nz["mean"].copy_(torch.where(act, new_mean, nz["mean"]))
            nz["var"].copy_(torch.where(act, new_var, nz["var"]))
            nz["std"].copy_(torch.where(act, new_var.sqrt(), nz["std"]))
            nz["count"].copy_(count)


__all__ = ["ENTROPY_CONST", "StackedActorCritic", "log_prob"]
