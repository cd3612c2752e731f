"""Parity of each piece of the batched bank with its rsl-rl / torch reference, arm by arm.

The whole-bank parity (tests/test_batched_bank.py) checks them together; these pin each one down:
GAE and advantage normalisation (``SlotRolloutStorage`` vs rsl-rl's ``PPO.compute_returns``), the
observation normaliser (``StackedActorCritic.update_normalizers`` vs ``EmpiricalNormalization``), and
the optimizer step (``StackedPPO`` gradient clipping + Adam vs ``clip_grad_norm_`` + ``torch.optim.Adam``).
"""

from __future__ import annotations

from types import SimpleNamespace

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.modules import EmpiricalNormalization
from tensordict import TensorDict

from orso_warp.arms import PPOConfig
from orso_warp.slot_storage import SlotRolloutStorage
from orso_warp.stacked_models import StackedActorCritic
from orso_warp.stacked_ppo import ADAM_BETAS, StackedPPO

N, T, D, A = 24, 6, 3, 2
SLICES = [slice(0, 7), None, slice(7, 24)]
CPU = torch.device("cpu")


def _storage() -> SlotRolloutStorage:
    st = SlotRolloutStorage(len(SLICES), N, T, {"actor": D, "critic": D}, True, A, 4, CPU)
    st.set_allocation(SLICES)
    return st


class _FixedCritic:
    """What PPO.compute_returns reads of a critic: last values for the bootstrap, no hidden state."""

    def __init__(self, values: torch.Tensor):
        self.values = values

    def __call__(self, obs) -> torch.Tensor:
        return self.values

    def get_hidden_state(self) -> None:
        return None

    def reset(self, hidden_state=None) -> None:
        pass


def test_gae_and_advantages_match_rsl_rl_per_arm():
    g = torch.Generator().manual_seed(0)
    st = _storage()
    st.rewards.copy_(torch.randn(T, N, generator=g))
    st.values.copy_(torch.randn(T, N, generator=g))
    st.dones.copy_((torch.rand(T, N, generator=g) < 0.2).float())
    last = torch.randn(N, generator=g)
    st.compute_returns(last, gamma=0.99, lam=0.95)
    for sl in filter(None, SLICES):
        n = sl.stop - sl.start
        ref = SimpleNamespace(num_transitions_per_env=T, values=st.values[:, sl, None].clone(),
                              rewards=st.rewards[:, sl, None].clone(), dones=st.dones[:, sl, None].bool(),
                              returns=torch.zeros(T, n, 1), advantages=None)
        learner = SimpleNamespace(storage=ref, gamma=0.99, lam=0.95, normalize_advantage_per_mini_batch=False,
                                  critic=_FixedCritic(last[sl, None]))
        PPO.compute_returns(learner, None)  # rsl-rl's own code on this arm's slots alone
        torch.testing.assert_close(st.returns[:, sl], ref.returns[..., 0])
        torch.testing.assert_close(st.advantages[:, sl], ref.advantages[..., 0])


def test_normalizer_update_matches_empirical_normalization_per_arm():
    g = torch.Generator().manual_seed(1)
    obs = TensorDict({"policy": torch.zeros(N, D)}, batch_size=[N])
    models = StackedActorCritic(len(SLICES), obs, A, PPOConfig(hidden_dims=(8,)), CPU)
    st = _storage()
    refs = [EmpiricalNormalization(D) for _ in SLICES]
    active = st.arm_active
    for _ in range(2):  # twice: the second update merges with the running statistics
        st.obs["actor"].copy_(3.0 + 2.0 * torch.randn(T, N, D, generator=g))
        models.update_normalizers(st, active)
        for k, sl in enumerate(SLICES):
            if sl is not None:
                refs[k].update(st.obs["actor"][:, sl].reshape(-1, D))
    for k, sl in enumerate(SLICES):
        nz = models.norm["actor"]
        torch.testing.assert_close(nz["mean"][k], refs[k]._mean[0])
        torch.testing.assert_close(nz["var"][k], refs[k]._var[0])
        torch.testing.assert_close(nz["std"][k], refs[k]._std[0])
        assert int(nz["count"][k]) == int(refs[k].count) == (0 if sl is None else 2 * T * (sl.stop - sl.start))


def test_clipped_adam_step_matches_torch_per_arm():
    g = torch.Generator().manual_seed(2)
    obs = TensorDict({"policy": torch.zeros(N, D)}, batch_size=[N])
    cfg = PPOConfig(hidden_dims=(8,), learning_rate=3e-3, max_grad_norm=0.5)
    models = StackedActorCritic(len(SLICES), obs, A, cfg, CPU)
    st = _storage()
    ppo = StackedPPO(models, st, cfg)
    actors_critics = [models.export_models(k) for k in range(len(SLICES))]
    opts = [torch.optim.Adam([*a.parameters(), *c.parameters()], lr=cfg.learning_rate, betas=ADAM_BETAS)
            for a, c in actors_critics]
    for _ in range(3):
        grad = torch.randn(len(SLICES), models.num_params, generator=g) * models.real_mask  # padding: no gradient
        for k, (actor, critic) in enumerate(actors_critics):
            if SLICES[k] is None:
                continue
            params = [*actor.parameters(), *critic.parameters()]
            for p, (_, name, shape, off, size) in zip(params, models.layout):
                p.grad = models.from_flat(name, shape, grad[k, off : off + size])
            torch.nn.utils.clip_grad_norm_(actor.parameters(), cfg.max_grad_norm)
            torch.nn.utils.clip_grad_norm_(critic.parameters(), cfg.max_grad_norm)
            opts[k].step()
        with torch.no_grad():
            ppo._clip_and_step(grad.clone(), *ADAM_BETAS)
    for k, (actor, critic) in enumerate(actors_critics):
        got_actor, got_critic = models.export_models(k)
        for ref, got in ((actor, got_actor), (critic, got_critic)):
            for (name, p), q in zip(ref.named_parameters(), got.parameters()):
                torch.testing.assert_close(q, p, rtol=1e-5, atol=1e-6, msg=lambda m, k=k, name=name: f"arm {k} {name}: {m}")
    assert ppo.adam_step.tolist() == [3.0, 0.0, 3.0]  # the arm without slots took no step
