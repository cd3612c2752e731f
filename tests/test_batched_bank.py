"""Parity of BatchedArmBank with K stock rsl-rl PPO learners (StockArmBank), and rsl-rl checkpoints.

Both banks see identical rollouts by teacher forcing: the test draws every step's actions and gives
them to both (the batched bank through its ``forced_actions`` hook, each stock learner through a
patched ``GaussianDistribution.sample``), and the minibatch permutations that rsl-rl's
``torch.randperm`` draws inside each stock update are recorded and handed to the batched bank
(``permutation_fn``). Everything else (values, log-probs, GAE, normalisers, losses, KL, learning
rates, clipping, Adam) is computed independently by each side and compared.
"""

from __future__ import annotations

import math

import pytest
import torch
from conftest import HostRoundTrips, assert_within_rounding_drift, nudge_one_ulp
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from orso_warp import slot_storage, stacked_models
from orso_warp.arms import PPOConfig, StockArmBank
from orso_warp.batched_bank import BatchedArmBank
from orso_warp.slot_storage import SlotRolloutStorage
from orso_warp.stacked_models import ALIGN, DIM_PAD

N, D, A = 64, 5, 3
RTOL, ATOL = 1e-5, 1e-6


def _cfg(**kw) -> PPOConfig:
    return PPOConfig(**{"num_steps_per_env": 8, "hidden_dims": (32, 16), "entropy_coef": 0.005, **kw})


class _Env:
    """Synthetic env: shifted/scaled Gaussian observations, reward from obs and actions, random dones."""

    def __init__(self, seed: int, device: str = "cpu"):
        self.g = torch.Generator().manual_seed(seed)
        self.device = device
        self.scale = torch.linspace(0.5, 3.0, D)
        self.shift = torch.linspace(-2.0, 2.0, D)

    def obs(self) -> TensorDict:
        obs = self.shift + self.scale * torch.randn(N, D, generator=self.g)
        return TensorDict({"policy": obs.to(self.device)}, batch_size=[N], device=self.device)

    def step(self, actions: torch.Tensor, obs: TensorDict):
        rew = obs["policy"][:, 0].cpu() - 0.1 * (actions.cpu() ** 2).sum(-1) + 0.05 * torch.randn(N, generator=self.g)
        dones = torch.rand(N, generator=self.g) < 0.08
        time_outs = dones & (torch.rand(N, generator=self.g) < 0.5)
        return self.obs(), rew.to(self.device), dones.to(self.device), {"time_outs": time_outs.to(self.device)}

    def actions(self) -> torch.Tensor:
        return (0.3 + 0.8 * torch.randn(N, A, generator=self.g)).to(self.device)


def _force_stock(stock: StockArmBank) -> dict:
    """Patch each stock learner's sampling to return the forced actions (its mean, drawing nothing, otherwise)."""
    forced = {"a": None}
    for k, learner in enumerate(stock.learners):
        dist = learner.actor.distribution

        def sample(dist=dist, k=k):
            if forced["a"] is not None:
                return forced["a"][stock.slices[k]].clone()
            return dist.mean  # inside update(): the sample is discarded

        dist.sample = sample
    return forced


def _banks(num_arms: int, cfg: PPOConfig, seed: int = 0, device: str = "cpu", graphs: bool = False,
           precision: str = "fp32", max_active_arms: int | None = None, compile: bool = False,
           slot_group: int | None = None):
    torch.manual_seed(seed)
    obs = TensorDict({"policy": torch.zeros(N, D, device=device)}, batch_size=[N], device=device)
    stock = StockArmBank(num_arms, obs, A, cfg, device)
    batched = BatchedArmBank(num_arms, obs, A, cfg, device, use_cuda_graphs=graphs, precision=precision,
                             max_active_arms=max_active_arms, slot_group=slot_group, compile=compile)
    for k in range(num_arms):
        batched.load_arm_state_dict(k, stock.arm_state_dict(k))
    return stock, batched


def _slices(*bounds) -> list[slice | None]:
    return [None if b is None else slice(*b) for b in bounds]


def _assert_state_close(sd_s: dict, sd_b: dict) -> None:
    for key in ("actor_state_dict", "critic_state_dict"):
        assert sd_s[key].keys() == sd_b[key].keys()
        for name in sd_s[key]:
            torch.testing.assert_close(sd_b[key][name], sd_s[key][name], rtol=RTOL, atol=ATOL, msg=f"{key} {name}")
    os_, ob = sd_s["optimizer_state_dict"], sd_b["optimizer_state_dict"]
    assert os_["state"].keys() == ob["state"].keys()
    for i in os_["state"]:
        assert float(os_["state"][i]["step"]) == float(ob["state"][i]["step"])
        for name in ("exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(ob["state"][i][name], os_["state"][i][name], rtol=RTOL, atol=ATOL)
    assert sd_b["learning_rate"] == pytest.approx(sd_s["learning_rate"], rel=1e-9)
    assert ob["param_groups"][0]["lr"] == pytest.approx(os_["param_groups"][0]["lr"], rel=1e-9)


def _recorded_update(stock: StockArmBank, monkeypatch) -> tuple[dict, dict[int, torch.Tensor]]:
    """``stock.update()``, recording the minibatch permutation each learner draws with torch.randperm."""
    recorded = []
    randperm = torch.randperm

    def recording_randperm(*args, **kwargs):
        recorded.append(randperm(*args, **kwargs))
        return recorded[-1]

    with monkeypatch.context() as m:
        m.setattr(torch, "randperm", recording_randperm)
        losses = stock.update()
    return losses, dict(zip(stock.active_arms(), recorded, strict=True))


def _replay(perms: dict[int, torch.Tensor]):
    def permutation_fn(arm: int, used: int) -> torch.Tensor:
        assert perms[arm].numel() == used
        return perms[arm]

    return permutation_fn


def _run_parity(
    num_arms: int, allocations: list[list[slice | None]], monkeypatch, cfg: PPOConfig | None = None, device="cpu",
    max_active_arms: int | None = None, slot_group: int | None = None,
):
    cfg = cfg or _cfg()
    stock, batched = _banks(num_arms, cfg, device=device, max_active_arms=max_active_arms, slot_group=slot_group)
    forced = _force_stock(stock)
    env = _Env(seed=1, device=device)
    obs = env.obs()
    for slices in allocations:
        stock.set_allocation(slices)
        batched.set_allocation(slices)
        with torch.inference_mode():
            for _ in range(cfg.num_steps_per_env):
                a = env.actions()
                forced["a"] = batched.forced_actions = a
                a_s, a_b = stock.act(obs).clone(), batched.act(obs).clone()
                for k in stock.active_arms():
                    torch.testing.assert_close(a_b[slices[k]], a_s[slices[k]])
                obs, rew, dones, extras = env.step(a, obs)
                stock.process_env_step(obs, rew, dones, extras)
                batched.process_env_step(obs, rew, dones, extras)
            stock.compute_returns(obs)
            batched.compute_returns(obs)
        forced["a"] = batched.forced_actions = None

        losses_s, perms = _recorded_update(stock, monkeypatch)
        batched.permutation_fn = _replay(perms)
        losses_b = batched.update()

        assert losses_b.keys() == losses_s.keys()
        for k in losses_s:
            for name in ("value", "surrogate", "entropy"):
                assert losses_b[k][name] == pytest.approx(losses_s[k][name], rel=RTOL, abs=ATOL), (k, name)
            assert losses_b[k]["learning_rate"] == pytest.approx(losses_s[k]["learning_rate"], rel=1e-9)
            assert losses_b[k]["policy_std"] == pytest.approx(losses_s[k]["policy_std"], rel=RTOL)
        for k in range(num_arms):
            _assert_state_close(stock.arm_state_dict(k), batched.arm_state_dict(k))
    return stock, batched


def _recorded_bmm(monkeypatch) -> list[tuple[bool, int, torch.dtype]]:
    """(gradients on, matrices, input dtype) of every ``torch.bmm`` call (the bank's MLPs make one a layer),
    appended to as they run."""
    calls: list[tuple[bool, int, torch.dtype]] = []
    bmm = torch.bmm

    def recording_bmm(h, w, *args, **kwargs):
        calls.append((torch.is_grad_enabled(), h.shape[0], h.dtype))
        return bmm(h, w, *args, **kwargs)

    monkeypatch.setattr(torch, "bmm", recording_bmm)
    return calls


def _recorded_matmuls(monkeypatch, chunked: bool, split_matrices: int = stacked_models.SPLIT_MATRICES,
                      min_rows: int = 8) -> list[tuple[bool, int, torch.dtype]]:
    """``_recorded_bmm``'s calls; with ``chunked``, the update's forward cuts its matmuls' rows into chunks at
    the test's small sizes (``stacked_models.SPLIT_MIN_ROWS`` lowered to ``min_rows``) as it does a GPU
    training's 24576-row minibatches, up to ``split_matrices`` matrices a matmul."""
    calls = _recorded_bmm(monkeypatch)
    if chunked:
        monkeypatch.setattr(stacked_models, "SPLIT_MIN_ROWS", min_rows)
        monkeypatch.setattr(stacked_models, "SPLIT_MATRICES", split_matrices)
    return calls


def _update_matmul_sizes(calls: list[tuple[bool, int, torch.dtype]]) -> set[int]:
    """The matrix counts of the recorded ``bmm`` calls made with gradients on (the update's)."""
    return {n for grad, n, _ in calls if grad}


@pytest.mark.parametrize("chunked", [False, True])
def test_parity_one_arm(monkeypatch, chunked):
    calls = _recorded_matmuls(monkeypatch, chunked)
    _run_parity(1, [_slices((0, N))] * 3, monkeypatch)
    # one arm's pair: 2 matrices of 128 rows, or each cut into 16 chunks of 8 rows (32 matrices)
    assert _update_matmul_sizes(calls) == ({32} if chunked else {2})


@pytest.mark.parametrize("chunked", [False, True])
def test_parity_uneven_arms(monkeypatch, chunked):
    calls = _recorded_matmuls(monkeypatch, chunked, split_matrices=64, min_rows=2)
    if chunked:  # blocks of an even row count (22), so they can be cut in 2
        monkeypatch.setattr(slot_storage, "BLOCKS_PER_ARM", 2)
    stock, batched = _run_parity(3, [_slices((0, 10), (10, 32), (32, 64))] * 3, monkeypatch)
    # the blocks' pairs: 28 matrices (enough for SPLIT_MATRICES' 32), or 16 (fewer than 64's half) each cut in 2
    st = batched.storage
    assert (st.num_update_blocks, st.update_block) == ((8, 22) if chunked else (14, 11))
    assert _update_matmul_sizes(calls) == ({32} if chunked else {28})
    # the adaptive schedule actually moved the learning rates
    assert any(learner.learning_rate != 1e-3 for learner in stock.learners)


def test_parity_allocation_changes(monkeypatch):
    allocations = [
        _slices((0, 10), (10, 32), (32, 64)),
        _slices(None, (0, 40), (40, 64)),  # arm 0 has no slots, arm 1 gains
        _slices((0, 20), None, (20, 64)),
        _slices((0, 10), (10, 32), (32, 64)),
    ]
    _run_parity(3, allocations, monkeypatch)


def test_parity_single_mode_blocks_without_padding(monkeypatch):
    """ORSO's single mode (one arm holds the batch at a time) builds the bank with max_active_arms=1: its
    blocks carry no padding rows, and the arms it moves the batch between still learn as stock rsl-rl."""
    cfg = _cfg(num_mini_batches=3)  # 64 slots x 8 steps / 3: minibatches of 170 and 171 rows
    allocations = [_slices((0, N), None, None), _slices(None, (0, N), None), _slices((0, N), None, None),
                   _slices(None, None, (0, N))]
    _, batched = _run_parity(3, allocations, monkeypatch, cfg, max_active_arms=1)
    st, T = batched.storage, cfg.num_steps_per_env
    assert st.num_rollout_blocks == math.ceil(N / st.rollout_block)  # every block a slot's row
    assert st.num_update_blocks == math.ceil(math.ceil(N * T / 3) / st.update_block)
    split = SlotRolloutStorage(3, N, T, {"actor": D, "critic": D}, True, A, 3, torch.device("cpu"))
    assert split.num_rollout_blocks == st.num_rollout_blocks + 2  # three arms with slots: two blocks of padding
    with pytest.raises(ValueError, match="at most 1 at once"):
        batched.set_allocation(_slices((0, 32), (32, N), None))


def test_parity_split_mode_blocks_without_padding(monkeypatch):
    """ORSO's split mode hands out whole blocks of worlds (``slot_group`` slots each, here 16): the bank's
    blocks divide them, so no block is padding (4 arms: 16 blocks a pass instead of 19 and 20), and arms
    gaining and losing blocks of worlds still learn as stock rsl-rl."""
    allocations = [_slices((0, 16), (16, 32), (32, 48), (48, 64)), _slices(None, (0, 32), (32, 48), (48, 64)),
                   _slices((0, 48), None, None, (48, 64)), _slices((0, 16), (16, 32), (32, 48), (48, 64))]
    _, batched = _run_parity(4, allocations, monkeypatch, max_active_arms=4, slot_group=16)
    st, padded = batched.storage, SlotRolloutStorage(4, N, 8, {"actor": D, "critic": D}, True, A, 4, torch.device("cpu"))
    assert (st.rollout_block, st.num_rollout_blocks, st.update_block, st.num_update_blocks) == (4, 16, 8, 16)
    assert (padded.num_rollout_blocks, padded.num_update_blocks) == (19, 20)
    with pytest.raises(ValueError, match="not whole groups of 16"):
        batched.set_allocation(_slices((0, 24), (24, 64), None, None))
    with pytest.raises(ValueError, match="does not divide"):
        SlotRolloutStorage(4, N, 8, {"actor": D, "critic": D}, True, A, 4, torch.device("cpu"), slot_group=24)


def test_block_padding_covers_every_allocation_of_m_arms():
    """m - 1 padding blocks suffice for any m arms with slots (the storage asserts it while laying out)."""
    gen = torch.Generator().manual_seed(0)
    for K, m, nm, n_envs, T in ((3, 3, 3, 64, 8), (5, 2, 4, 97, 5), (8, 8, 4, 130, 3), (4, 1, 2, 33, 7)):
        st = SlotRolloutStorage(K, n_envs, T, {"actor": D, "critic": D}, True, A, nm, torch.device("cpu"),
                                max_active_arms=m)
        for _ in range(50):
            holders = torch.randperm(K, generator=gen)[: int(torch.randint(1, m + 1, (1,), generator=gen))]
            cuts = sorted(torch.randperm(n_envs - 1, generator=gen)[: len(holders) - 1].add(1).tolist())
            bounds = [0, *cuts, n_envs]
            slices: list[slice | None] = [None] * K
            for j, k in enumerate(holders.tolist()):
                slices[k] = slice(bounds[j], bounds[j + 1])
            if min(b - a for a, b in zip(bounds, bounds[1:], strict=False)) * T < nm:
                continue
            st.set_allocation(slices)
            assert int(st.u_mask.sum()) == sum(int(st.arm_mb_size[k].max()) for k in holders.tolist())


def test_parity_uneven_minibatches(monkeypatch):
    """rsl-rl 6.x uses every sample: with L = n*T not a multiple of num_mini_batches, minibatch i is
    permutation positions [i*L // nm, (i+1)*L // nm), so the sizes differ (80 samples / 3 = 26, 27, 27)."""
    cfg = _cfg(num_mini_batches=3)
    _run_parity(3, [_slices((0, 10), (10, 33), (33, 64))] * 2, monkeypatch, cfg)


def test_parity_without_normalization_fixed_schedule(monkeypatch):
    cfg = _cfg(obs_normalization=False, schedule="fixed", entropy_coef=0.0)
    _run_parity(2, [_slices((0, 24), (24, 64))] * 3, monkeypatch, cfg)


def test_reward_scale_is_what_both_learners_see(monkeypatch):
    """ppo.reward_scale multiplies the reward each learner stores (the env's reward is left as it is), the
    same in both banks."""
    cfg = _cfg(reward_scale=0.01)
    _run_parity(2, [_slices((0, 24), (24, 64))] * 2, monkeypatch, cfg)
    stock, batched = _banks(1, cfg)
    env = _Env(seed=2)
    obs = env.obs()
    for bank in (stock, batched):
        bank.set_allocation(_slices((0, N)))
    with torch.inference_mode():
        stock.act(obs), batched.act(obs)
        obs, rew, dones, _ = env.step(env.actions(), obs)
        no_time_outs = {"time_outs": torch.zeros_like(dones)}
        stock.process_env_step(obs, rew, dones, no_time_outs)
        batched.process_env_step(obs, rew, dones, no_time_outs)
    torch.testing.assert_close(batched.storage.rewards[0], rew * 0.01)
    torch.testing.assert_close(stock.learners[0].storage.rewards[0].squeeze(-1), rew * 0.01)


def _train_stock_once(stock: StockArmBank, slices) -> None:
    env = _Env(seed=2)
    obs = env.obs()
    stock.set_allocation(slices)
    with torch.inference_mode():
        for _ in range(stock.cfg.num_steps_per_env):
            actions = stock.act(obs)
            obs, rew, dones, extras = env.step(actions, obs)
            stock.process_env_step(obs, rew, dones, extras)
        stock.compute_returns(obs)
    stock.update()


def test_checkpoint_round_trip():
    cfg = _cfg()
    stock, batched = _banks(2, cfg)
    _train_stock_once(stock, _slices((0, 20), (20, 64)))
    fresh = StockArmBank(2, TensorDict({"policy": torch.zeros(N, D)}, batch_size=[N]), A, cfg, "cpu")
    for k in range(2):
        sd = stock.arm_state_dict(k)
        batched.load_arm_state_dict(k, sd)
        fresh.load_arm_state_dict(k, batched.arm_state_dict(k))
        back = fresh.arm_state_dict(k)
        for key in ("actor_state_dict", "critic_state_dict"):
            for name, t in sd[key].items():
                assert torch.equal(back[key][name], t), (key, name)
        for i, st in sd["optimizer_state_dict"]["state"].items():
            for name, t in st.items():
                assert torch.equal(back["optimizer_state_dict"]["state"][i][name], t), (i, name)
        assert back["learning_rate"] == sd["learning_rate"]


def test_exported_policy_runs_in_rsl_rl():
    cfg = _cfg()
    stock, batched = _banks(2, cfg)
    _train_stock_once(stock, _slices((0, 20), (20, 64)))
    for k in range(2):
        batched.load_arm_state_dict(k, stock.arm_state_dict(k))
    obs = _Env(seed=3).obs()
    rcfg = cfg.rsl_rl_cfg()
    kw = {key: v for key, v in rcfg["actor"].items() if key != "class_name"}
    for k in range(2):
        actor = MLPModel(obs, rcfg["obs_groups"], "actor", A, **kw)
        actor.load_state_dict(batched.arm_state_dict(k)["actor_state_dict"], strict=True)
        expected = batched.act_inference(obs, k)
        with torch.no_grad():
            torch.testing.assert_close(actor(obs), expected, rtol=RTOL, atol=ATOL)
            torch.testing.assert_close(batched.policy(k)(obs), expected, rtol=RTOL, atol=ATOL)
            torch.testing.assert_close(stock.act_inference(obs, k), expected, rtol=RTOL, atol=ATOL)
            torch.testing.assert_close(batched.stock_learner(k).actor(obs), expected, rtol=RTOL, atol=ATOL)


def test_sampling_path_smoke():
    """The graph-free sampling path (own noise, own permutations) trains and keeps arms independent."""
    cfg = _cfg()
    _, batched = _banks(3, cfg)
    before = batched.arm_state_dict(1)
    env = _Env(seed=4)
    obs = env.obs()
    batched.set_allocation(_slices((0, 30), None, (30, 64)))
    for _ in range(2):
        with torch.inference_mode():
            for _ in range(cfg.num_steps_per_env):
                actions = batched.act(obs)
                assert actions.shape == (N, A) and torch.isfinite(actions).all()
                obs, rew, dones, extras = env.step(actions, obs)
                batched.process_env_step(obs, rew, dones, extras)
            batched.compute_returns(obs)
        losses = batched.update()
        assert sorted(losses) == [0, 2]
        assert all(all(map(lambda x: x == x, d.values())) for d in losses.values())
    after = batched.arm_state_dict(1)  # arm 1 had no slots: untouched, optimizer still empty
    for name, t in before["actor_state_dict"].items():
        assert torch.equal(after["actor_state_dict"][name], t)
    assert after["optimizer_state_dict"]["state"] == {}


@pytest.mark.parametrize("one_arm", [False, True])
def test_stored_layout_is_aligned_and_its_padding_never_learns(one_arm):
    """The aligned, padded parameter layout (stacked_models.py): every piece and every arm's row starts on
    ALIGN floats and Linear sizes are rounded up to DIM_PAD (5 observations -> 8, 3 actions -> 8); after
    updates with the bank's own sampling, by blocks (three arms) or by one matmul over all rows (one arm
    at a time), the padding of the weights and of Adam's moments is still exactly zero while the real
    parameters learned, and ``real_mask`` covers exactly the rsl-rl models' parameters."""
    _, batched = _banks(3, _cfg(), max_active_arms=1 if one_arm else None)
    m = batched.models
    assert m.num_params % ALIGN == 0 and all(off % ALIGN == 0 for *_, off, _ in m.layout)
    assert all(n % DIM_PAD == 0 for _, name, *_ in m.layout if name.startswith("mlp.") for n in m.stored[name])
    assert m.num_params == 2 * m.region_size and all(  # the critic's region: the actor's offsets
        off == m.region_size + next(o for net, n, _, o, _ in m.layout if net == "actor" and n == name)
        for net, name, _, off, _ in m.layout if net == "critic")
    actor, critic = m.export_models(0)
    assert int(m.real_mask.sum()) == sum(p.numel() for p in (*actor.parameters(), *critic.parameters()))
    pad = ~m.real_mask
    assert pad.any()
    allocations = ([_slices((0, N), None, None), _slices(None, None, (0, N))] if one_arm
                   else [_slices((0, 30), None, (30, 64))] * 2)
    _own_sampling_run(batched, allocations, seed=5)
    for t in (m.flat.detach(), batched.ppo.exp_avg, batched.ppo.exp_avg_sq):
        assert torch.count_nonzero(t[:, pad]) == 0
    trained = [0, 2]
    assert (batched.ppo.exp_avg[trained][:, m.real_mask] != 0).any(dim=1).all()
    assert torch.count_nonzero(batched.ppo.exp_avg[1]) == 0  # arm 1 never held slots


cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")


@cuda
def test_parity_allocation_changes_cuda(monkeypatch):
    allocations = [_slices((0, 10), (10, 32), (32, 64)), _slices(None, (0, 40), (40, 64))] * 2
    _run_parity(3, allocations, monkeypatch, device="cuda")


def _own_sampling_run(batched: BatchedArmBank, allocations, seed: int, noises: list | None = None) -> list[dict]:
    """Rollouts with the bank's own sampling and an update per allocation; ``noises`` collects each step's
    Gaussian draw (the bank's noise buffer after act)."""
    env = _Env(seed=seed, device=str(batched.device))
    obs = env.obs()
    out = []
    torch.manual_seed(seed)
    for slices in allocations:
        batched.set_allocation(slices)
        with torch.inference_mode():
            for _ in range(batched.cfg.num_steps_per_env):
                actions = batched.act(obs)
                if noises is not None:
                    noises.append(batched._noise.clone())
                obs, rew, dones, extras = env.step(actions, obs)
                batched.process_env_step(obs, rew, dones, extras)
            batched.compute_returns(obs)
        out.append(batched.update())
    return out


def _assert_runs_close(runs: list[list[dict]], states: list[list[dict]], rtol: float, atol: float) -> None:
    for first, second in zip(*runs):
        assert first.keys() == second.keys()
        for k in first:
            for name in first[k]:
                assert second[k][name] == pytest.approx(first[k][name], rel=rtol, abs=atol), (k, name)
    for sd_1, sd_2 in zip(*states):
        for key in ("actor_state_dict", "critic_state_dict"):
            for name in sd_1[key]:
                torch.testing.assert_close(sd_2[key][name], sd_1[key][name], rtol=rtol, atol=atol)


@cuda
def test_cuda_graphs_match_eager():
    """Graph replay equals the eager CUDA path (same seeds: the graphs draw the same random numbers)."""
    cfg = _cfg()
    allocations = [_slices((0, 10), (10, 32), (32, 64)), _slices(None, (0, 40), (40, 64))] * 2
    runs, states = [], []
    for graphs in (False, True):
        _, batched = _banks(3, cfg, seed=0, device="cuda", graphs=graphs)
        runs.append(_own_sampling_run(batched, allocations, seed=5))
        states.append([batched.arm_state_dict(k) for k in range(3)])
        if graphs:
            assert batched._g_update.graph is not None and batched._g_act.graph is not None
    _assert_runs_close(runs, states, rtol=1e-4, atol=1e-5)


def _bf16_against_fp32(device: str = "cpu", graphs: bool = False, compile: bool = False) -> None:
    """learner_precision="bf16": the hidden layers' matmuls run in bfloat16 (the output layers' in fp32), the means,
    values, parameters and Adam stay fp32, the padding stays exactly zero; three arms on changing slots with
    the bank's own sampling end nearer the fp32 run than a run with a 10% higher learning rate does (Adam's
    normalised steps turn bf16's rounding into weight differences of ~4% of how far the weights moved on the
    CPU; the learning curve is the real check, docs/benchmarks.md), with value losses within 1%."""
    allocations = [_slices((0, 10), (10, 32), (32, 64)), _slices(None, (0, 40), (40, 64))] * 2
    flats, runs = {}, {}
    for label, precision, kw in (("fp32", "fp32", {}), ("bf16", "bf16", {}), ("lr+10%", "fp32", {"learning_rate": 1.1e-3})):
        _, batched = _banks(3, _cfg(**kw), seed=0, device=device, graphs=graphs, precision=precision, compile=compile)
        m = batched.models
        flats["init"] = m.flat.detach().clone()
        # (not under compile, where Dynamo would trace the recording hook; under graphs the captures record)
        with pytest.MonkeyPatch.context() as mp:
            calls = [] if compile else _recorded_bmm(mp)
            runs[label] = _own_sampling_run(batched, allocations, seed=5)
        dtypes = [dtype for _, _, dtype in calls]
        flats[label] = m.flat.detach().clone()
        if not compile:  # (every forward: its hidden layers' matmuls in the precision's dtype, the output's in fp32)
            half, full = dtypes.count(torch.bfloat16), dtypes.count(torch.float32)
            assert full > 0 and half + full == len(dtypes)
            assert half == (len(m._linear) - 1) * full if precision == "bf16" else half == 0
        else:
            assert batched.compile_errors() == {}
        if graphs:
            assert batched._g_update.graph is not None and batched._g_act.graph is not None
        assert m.flat.dtype == batched.ppo.exp_avg.dtype == torch.float32
        for t in (m.flat.detach(), batched.ppo.exp_avg, batched.ppo.exp_avg_sq):
            assert torch.count_nonzero(t[:, ~m.real_mask]) == 0
        P = m.pieces(m.flat.detach()[m.num_arms - 1 :])
        x = torch.randn(1, 7, D, device=device)
        mu, v = m.forward(P, m.paired_input(x, x, one_set=True))
        assert mu.dtype == v.dtype == torch.float32 and mu.shape == (1, 7, A) and v.shape == (1, 7)

    def distance(label: str) -> float:
        return float((flats[label] - flats["fp32"]).norm() / (flats["fp32"] - flats["init"]).norm())

    assert 0.0 < distance("bf16") < distance("lr+10%"), (distance("bf16"), distance("lr+10%"))
    for full, half in zip(runs["fp32"], runs["bf16"]):
        for k in full:
            assert half[k]["value"] == pytest.approx(full[k]["value"], rel=1e-2)
    print(f"bf16 {distance('bf16'):.3g} of the weights' movement from fp32's, lr+10% {distance('lr+10%'):.3g}")


def test_bf16_hidden_layers_learn_as_fp32_does_and_padding_never_learns():
    _bf16_against_fp32()


@cuda
@pytest.mark.parametrize("compile", [False, True])
def test_bf16_in_cuda_graphs_learns_as_fp32_does(compile):
    _bf16_against_fp32("cuda", graphs=True, compile=compile)


@cuda
def test_tf32_graphs_are_captured_in_tf32_and_stay_close():
    """learner_precision="tf32": the graphs captured under it multiply in TF32 (the results differ from
    fp32 in the last bits), PPO's numbers stay within TF32's rounding, and the process setting is kept."""
    cfg = _cfg()
    allocations = [_slices((0, 10), (10, 32), (32, 64)), _slices(None, (0, 40), (40, 64))]
    before = torch.get_float32_matmul_precision()
    runs, states = [], []
    for precision in ("fp32", "tf32"):
        _, batched = _banks(3, cfg, seed=0, device="cuda", graphs=True, precision=precision)
        runs.append(_own_sampling_run(batched, allocations, seed=5))
        states.append([batched.arm_state_dict(k)["actor_state_dict"] for k in range(3)])
        assert batched._g_update.graph is not None
    assert torch.get_float32_matmul_precision() == before
    differs = False
    for sd_f, sd_t in zip(*states):
        for name in sd_f:
            torch.testing.assert_close(sd_t[name], sd_f[name], rtol=2e-2, atol=2e-3)
            differs |= not torch.equal(sd_t[name], sd_f[name])
    assert differs, "tf32 gave bit-identical weights: the graphs were not captured in TF32"
    for full, tf32 in zip(*runs):
        for k in full:
            assert tf32[k]["value"] == pytest.approx(full[k]["value"], rel=5e-2, abs=1e-3)


def test_matmul_precision_is_scoped_to_cuda_learners():
    """The learner's TF32 setting is set inside the block and restored after; CPU banks leave it alone."""
    from orso_warp.arms import matmul_precision

    before = torch.get_float32_matmul_precision()
    with matmul_precision("tf32", "cpu"):
        assert torch.get_float32_matmul_precision() == before
    with matmul_precision("tf32", "cuda"):  # only the setting: no CUDA device needed
        assert torch.get_float32_matmul_precision() == "high"
        with matmul_precision("fp32", torch.device("cuda", 0)):
            assert torch.get_float32_matmul_precision() == "highest"
        assert torch.get_float32_matmul_precision() == "high"
    assert torch.get_float32_matmul_precision() == before


def test_rollout_and_update_have_no_host_round_trips():
    """Inside an iteration (rollout steps, returns, the stacked PPO update) the bank never waits for
    the device; only ``update()``'s final per-arm loss report reads values back, once."""
    cfg = _cfg()
    _, batched = _banks(3, cfg)
    batched.set_allocation(_slices((0, 20), None, (20, 64)))
    env = _Env(3)
    obs = env.obs()
    batched.act(obs)  # first call of each path outside the recorder
    with HostRoundTrips() as rec:
        with torch.inference_mode():
            for _ in range(cfg.num_steps_per_env):
                actions = batched.act(obs)
                obs, rew, dones, extras = env.step(actions, obs)
                batched.process_env_step(obs, rew, dones, extras)
            batched.compute_returns(obs)
    assert rec.seen == []
    with HostRoundTrips() as rec:
        batched._g_update()  # the stacked PPO update (epochs x minibatches, all arms), graph-captured on CUDA
    assert rec.seen == []


def _compiled_functions(batched: BatchedArmBank) -> list:
    return [batched._policy_sample, batched.ppo._minibatch_loss, batched.ppo._optimizer_step]


def _compiled_against_eager(device: str, graphs: bool) -> None:
    """learner_compile: the compiled policy step, minibatch loss and optimizer step train as the eager
    functions do (same seeds, same draws; fused kernels round differently in the last bits), for one arm
    on the whole batch (the human baseline) and for three arms on changing slots.

    On CUDA with a fixed learning rate: rsl-rl's adaptive schedule raises the rate when the mean KL is
    above 0 and below its target, and on an H100 (2026-12-21) the update's first minibatch, whose policy
    has not moved, gave a KL of exactly 0 eagerly and 2e-14 compiled (two kernels evaluating one policy),
    so the two runs took different rates from there. rsl-rl's own learner does the same wherever its
    rollout and update kernels differ (the stock-parity tests here match it, rounding-level KL and all), so
    that is rsl-rl's behaviour, not the compiled code's error; the schedule itself is compiled and checked
    on the CPU, where the two KLs agree."""
    cfg = _cfg(schedule="fixed") if device == "cuda" else _cfg()
    for num_arms, allocations in ((1, [_slices((0, 64))] * 2),
                                  (3, [_slices((0, 10), (10, 32), (32, 64)), _slices(None, (0, 40), (40, 64))])):
        _compiled_run_against_eager(cfg, num_arms, allocations, device, graphs)


def _compiled_run_against_eager(cfg: PPOConfig, num_arms: int, allocations, device: str, graphs: bool) -> None:
    """On the CPU Inductor's code matches eager to 1e-4; on CUDA its fused reductions round otherwise and PPO's
    Adam steps grow that over the updates, so there the compiled run is held to the drift of an eager run from
    one-ulp-nudged weights (``assert_within_rounding_drift``)."""
    runs, states, noises = [], [], []
    cases = [(False, False), (True, False)] + ([(False, True)] if device == "cuda" else [])
    for compile, nudged in cases:
        _, batched = _banks(num_arms, cfg, seed=0, device=device, graphs=graphs, compile=compile)
        if nudged:
            nudge_one_ulp(batched.models.flat)
        noises.append([])
        runs.append(_own_sampling_run(batched, allocations, seed=5, noises=noises[-1]))
        states.append([batched.arm_state_dict(k) for k in range(num_arms)])
        if compile:
            fns = _compiled_functions(batched)
            assert [type(f).__name__ for f in fns] == ["CompiledWithFallback"] * 3
            errors = batched.compile_errors()
            assert errors == {}, f"compilation fell back to eager: {errors}"
            if graphs:
                assert batched._g_update.graph is not None and batched._g_act.graph is not None
    for step, (eager, comp) in enumerate(zip(noises[0], noises[1], strict=True)):  # the same draws, or nothing
        assert torch.equal(eager, comp), f"{num_arms} arm(s), step {step}: the compiled run drew other noise"
    if device == "cuda":
        eager, comp, twin = (_run_fields(r, s) for r, s in zip(runs, states, strict=True))
        assert_within_rounding_drift(eager, comp, twin)
    else:
        _assert_runs_close(runs, states, rtol=1e-4, atol=1e-5)


def _run_fields(run: list[dict], states: list[dict]) -> dict[str, list[float]]:
    """A run's numbers by name: every update's per-arm losses, then every arm's final weights."""
    fields = {f"update {i} arm {k} {name}": [v] for i, losses in enumerate(run)
              for k in losses for name, v in losses[k].items()}
    for k, sd in enumerate(states):
        for key in ("actor_state_dict", "critic_state_dict"):
            fields.update({f"arm {k} {key} {name}": t.flatten().tolist() for name, t in sd[key].items()})
    return fields


def test_rounding_drift_check_tells_rounding_from_a_change():
    """The CUDA tests' yardstick (``assert_within_rounding_drift``) passes another rounding-level run (weights
    nudged the other way) and fails a 2% change of one PPO coefficient; three arms on changing slots."""
    allocations = [_slices((0, 10), (10, 32), (32, 64)), _slices(None, (0, 40), (40, 64))]

    def fields(cfg: PPOConfig, nudge_seed: int | None = None) -> dict[str, list[float]]:
        _, batched = _banks(3, cfg, seed=0)
        if nudge_seed is not None:
            nudge_one_ulp(batched.models.flat, seed=nudge_seed)
        run = _own_sampling_run(batched, allocations, seed=5)
        return _run_fields(run, [batched.arm_state_dict(k) for k in range(3)])

    ref, twin = fields(_cfg()), fields(_cfg(), nudge_seed=0)
    assert twin != ref
    assert_within_rounding_drift(ref, fields(_cfg(), nudge_seed=1), twin)
    with pytest.raises(AssertionError, match="one-ulp-nudged"):
        assert_within_rounding_drift(ref, fields(_cfg(entropy_coef=0.0051)), twin)


def test_compiled_learner_matches_eager_cpu():
    _compiled_against_eager("cpu", graphs=False)


@cuda
def test_compiled_learner_matches_eager_cuda():
    """On CUDA without graphs: tells a difference of Inductor's CUDA code from one of graph capture."""
    _compiled_against_eager("cuda", graphs=False)


@cuda
def test_compiled_learner_in_cuda_graphs_matches_eager():
    _compiled_against_eager("cuda", graphs=True)


def test_compile_failure_falls_back_to_eager(caplog):
    """A function torch.compile cannot take whole (here: a graph break) runs eagerly, with the reason logged."""
    from orso_warp.compiled import compiled

    def host_read(x: torch.Tensor) -> torch.Tensor:
        torch._dynamo.graph_break()  # what untraceable code (a host read, a C extension) amounts to
        return x * 3.0

    fn = compiled(host_read, "host_read", enabled=True)
    x = torch.arange(3.0)
    with caplog.at_level("WARNING", logger="orso_warp.compiled"):
        torch.testing.assert_close(fn(x), x * 3.0)
    assert fn.error is not None and "host_read" in caplog.text
    torch.testing.assert_close(fn(x), x * 3.0)  # eager from then on
    assert compiled(host_read, "host_read", enabled=False) is host_read
