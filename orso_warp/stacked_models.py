"""K rsl-rl actor-critics as stacked tensors: one flat parameter row per arm, one normaliser per arm.

Every arm's actor and critic parameters live in one flat tensor ``flat`` (num_arms, num_params), in
rsl-rl's parameter order (actor then critic; Linear weights stored transposed, (in, out), for
``bmm``). A forward pass gathers one row per *block* of samples (every block belongs to one arm) and
runs ``baddbmm`` over all blocks at once; where one arm owns every block (ORSO's single mode, one
learner), one row for all of them and one ``addmm`` over all rows.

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


def log_prob(a: torch.Tensor, mu: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """torch.distributions.Normal.log_prob summed over the last dim."""
    return (-((a - mu) ** 2) / (2 * std**2) - std.log() - LOG_SQRT_2PI).sum(-1)


class StackedActorCritic:
    """The parameters (``flat``) and normaliser buffers (``norm``) of K actor-critics, and their batched forward."""

    def __init__(self, num_arms: int, obs: TensorDict, num_actions: int, cfg: PPOConfig, device: torch.device):
        self.num_arms = K = num_arms
        self.num_actions = num_actions
        self.cfg = cfg
        self.device = dev = device
        rcfg = cfg.rsl_rl_cfg()
        self.obs_groups = {"actor": rcfg["obs_groups"]["actor"], "critic": rcfg["obs_groups"]["critic"]}
        self.shared_obs = self.obs_groups["actor"] == self.obs_groups["critic"]
        self.obs_template = obs[:1].clone().to(dev)
        self._act = resolve_nn_activation(cfg.activation)

        models = [self.new_models() for _ in range(K)]  # rsl-rl's own initialisation, K draws in arm order
        self.layout: list[tuple[str, str, tuple[int, ...], int, int]] = []
        """(net, parameter name, rsl-rl shape, offset, stored size) of every parameter, in rsl-rl's order."""
        off = 0
        self._chunks: list[int] = []
        """``flat``'s row as consecutive chunks: each piece, then the gap to the next aligned offset."""
        for net, model in zip(("actor", "critic"), models[0]):
            for name, p in model.named_parameters():
                size = math.prod(stored_shape(name, tuple(p.shape)))
                self.layout.append((net, name, tuple(p.shape), off, size))
                gap = _round_up(off + size, ALIGN) - off - size
                self._chunks += [size, gap]
                off += size + gap
            if net == "actor":
                self.num_actor_params = off
                """Where the critic's parameters start (the actor's gradient norm is over [0, this))."""
        self.num_params = off
        self._linear = {
            net: [e[1] for e in self.layout if e[0] == net and e[1].startswith("mlp.") and len(e[2]) == 2]
            for net in ("actor", "critic")
        }
        self._out_dim = {net: next(e[2][0] for e in reversed(self.layout) if e[0] == net and e[1] in self._linear[net])
                         for net in ("actor", "critic")}
        std_entry = next(e for e in self.layout if e[1] == "distribution.std_param")
        self.std_name, self.std_offset = f"actor.{std_entry[1]}", std_entry[3]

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

    @staticmethod
    def to_flat(name: str, t: torch.Tensor) -> torch.Tensor:
        """An rsl-rl parameter (or its Adam moment) as its stored flat segment (padding zero)."""
        shape = tuple(t.shape)
        stored = stored_shape(name, shape)
        if stored == shape and not (name.endswith("weight") and t.dim() == 2):
            return t.reshape(-1)
        out = t.new_zeros(stored)
        if t.dim() == 2:  # a Linear weight (out, in), stored transposed
            out[: shape[1], : shape[0]] = t.t()
        else:
            out[: shape[0]] = t
        return out.reshape(-1)

    @staticmethod
    def from_flat(name: str, shape: tuple[int, ...], seg: torch.Tensor) -> torch.Tensor:
        """Inverse of ``to_flat``: a tensor of its own (a view would alias the stacked storage, and
        ``torch.save`` of a view writes the whole storage it belongs to)."""
        stored = stored_shape(name, shape)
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
        """Split block-gathered parameters (blocks, num_params) into named (blocks, ...) views (stored
        shapes: weights (blocks, in', out'), biases (blocks, 1, out'); one split, so its backward is one
        kernel)."""
        out = {}
        for (net, name, shape, _, _), piece in zip(self.layout, F.split(self._chunks, dim=1)[::2]):
            stored = stored_shape(name, shape)
            if name.endswith("weight") and len(shape) == 2:
                out[f"{net}.{name}"] = piece.view(-1, *stored)
            elif name.endswith("bias"):
                out[f"{net}.{name}"] = piece.view(-1, 1, stored[0])
            else:
                out[f"{net}.{name}"] = piece
        return out

    @staticmethod
    def pad_input(x: torch.Tensor) -> torch.Tensor:
        """Observations (..., D) with the zero columns of the stored input width appended (the update pads
        its minibatches once this way instead of in each minibatch's ``mlp``)."""
        pad = _round_up(x.shape[-1], DIM_PAD) - x.shape[-1]
        return torch.nn.functional.pad(x, (0, pad)) if pad else x

    def mlp(self, net: str, P: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """(blocks, rows, in) -> (blocks, rows, out) through ``net``'s MLP with per-block weights; with one
        weight set for every block (``P``'s pieces of leading size 1), one matmul over all rows."""
        layers = self._linear[net]
        x = self.pad_input(x)  # the stored input size (module docstring): zero columns, if not padded yet
        blocks, rows, w_in = x.shape
        one_set = P[f"{net}.{layers[0]}"].shape[0] == 1
        if one_set:
            x = x.reshape(blocks * rows, w_in)
        for i, wname in enumerate(layers):
            w, b = P[f"{net}.{wname}"], P[f"{net}.{wname[:-6]}bias"]
            x = torch.addmm(b[0, 0], x, w[0]) if one_set else torch.baddbmm(b, x, w)
            if i < len(layers) - 1:
                x = self._act(x)
        out = self._out_dim[net]
        return x[..., :out].reshape(blocks, rows, out)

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
