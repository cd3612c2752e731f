"""The ORSO loop: K reward candidates, K PPO arms on one env batch, a bandit giving out the slots.

Read top to bottom:

1. ``OrsoConfig``: every knob, with the paper's defaults (budget B x n_iters, N = n_iters // 100).
2. ``Orso.__init__``: task, candidates (validated by rejection sampling), env, arm bank, selector.
3. ``Orso.run``: while budget is left, one *selection step*:
   allocate slots (``single``: the chosen arm gets every slot and its own saved sim state back;
   ``split``: blocks of slots to several arms at once, a slot that changes arm is reset) ->
   N PPO iterations of every arm that has slots -> per-arm utility from the task metric of its own
   episodes (never its reward) -> selector update -> history row, checkpoint, progress.
4. Outputs in the run folder (see ``run_dir.py``), and ``--resume`` from the last completed step.
5. Iterative improvement (``--generator parametric|llm --rounds R``): before each step, if the
   current candidate set is done (``rounds.round_trigger``: an arm reached n_iters, or the paper's
   regret test against the best-so-far), a new set of K candidates is generated (half from scratch,
   half conditioned on the best so far) and replaces every arm by a fresh learner
   (``_new_round``). The best-so-far across rounds is kept (``best_overall``, ``RUN_DIR/best/``).
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from orso_warp import rounds
from orso_warp.arms import ArmBank, PPOConfig, StockArmBank
from orso_warp.candidates import (
    CandidateError,
    GuardedReward,
    RewardCandidate,
    candidate_files,
    candidate_from_code,
    metric_candidate_code,
    validate_candidates,
    validator_for,
)
from orso_warp.env import EnvConfig, OrsoEnv, RewardSlot
from orso_warp.generate.llm import LLMConfig
from orso_warp.run_dir import RunDir, atomic_torch_save, atomic_write_json, json_safe
from orso_warp.selectors import Selector, make_selector, weighted_step_utility
from orso_warp.task import get_task

log = logging.getLogger(__name__)


@dataclass
class OrsoConfig:
    """One ORSO run. Budget and step sizes follow the paper (../shared/research/orso.md)."""

    task: str = "humanoid"
    """Task name (envs/<name>/task.py) or a path to a task file."""
    candidates: str | None = None
    """Folder of reward candidates (*.py). Default: the task's shipped set, rewards/<task>/."""
    baseline: Literal["none", "human", "metric"] = "none"
    """Train one arm on the human reward or on the task metric alone ("no design") instead."""
    selector: str = "d3rb"
    """d3rb, ed2rb, exp3, ucb, etc, eps_greedy, round_robin or naive (Eureka-style)."""
    selector_args: dict[str, float] = field(default_factory=dict)
    """Selector constants, e.g. {"c": 2.0}; see selectors.py for each one's defaults."""
    mode: Literal["single", "split"] = "single"
    """single: all slots to the chosen arm (the paper). split: slot blocks to several arms per step."""
    num_blocks: int = 8
    """split mode: the batch is cut into this many equal blocks of slots."""
    num_envs: int = 4096
    device: str | None = None
    """cpu, cuda, cuda:N; None picks CUDA when present."""
    budget: float = 5.0
    """B: total PPO iterations = B x n_iters, summed over all arms (counted in env steps)."""
    n_iters: int = 1000
    """PPO iterations of one full training of one policy."""
    iters_per_step: int | None = None
    """N, PPO iterations per selection step. Default max(1, n_iters // 100)."""
    utility_gamma: float = 0.9
    """g in wacs = sum_j cs_j g^(L-1-j) / sum_j g^(L-1-j): recent iterations of a step weigh more."""
    metric_window: int = 32
    """cs_j = mean task metric of an arm's most recent episodes (at least this many, whole iterations)."""
    bank: Literal["stock", "batched"] = "stock"
    """stock: one rsl-rl PPO per arm (reference). batched: the stacked bank (batched_bank.py)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    seed: int = 0
    run_dir: str | None = None
    """Run folder. Default runs/<task>-<selector>-<mode>-<time>."""
    validation_envs: int = 16
    validation_steps: int = 50
    record_episodes: int = 1
    """Episodes of the best arm recorded to MCAP when the run ends (0: none)."""
    human_run: str | None = None
    """Run folder of a --baseline human run: gives the human-normalised score in the summary."""
    sparse_run: str | None = None
    """Run folder of a --baseline metric run (the 'sparse' score of the normalisation)."""
    progress: bool = True
    generator: Literal["none", "parametric", "llm"] = "none"
    """Iterative improvement: how new candidate sets are made within the run (none: keep the first set)."""
    rounds: int = 1
    """Most candidate sets per run (the first set included): rounds - 1 regenerations at most."""
    llm: LLMConfig = field(default_factory=LLMConfig)
    """--generator llm: the OpenAI-compatible endpoint (OpenAI, vLLM, Ollama, ...) and its sampling/retry settings."""

    def validate(self) -> None:
        def bad(msg: str):
            raise ValueError(f"bad config: {msg}")

        if self.num_envs < 1:
            bad(f"num_envs must be >= 1, got {self.num_envs}")
        if self.budget <= 0 or not math.isfinite(self.budget):
            bad(f"budget must be a positive number, got {self.budget}")
        if self.n_iters < 1:
            bad(f"n_iters must be >= 1, got {self.n_iters}")
        if self.iters_per_step is not None and self.iters_per_step < 1:
            bad(f"iters_per_step must be >= 1, got {self.iters_per_step}")
        if self.mode not in ("single", "split"):
            bad(f"mode must be 'single' or 'split', got {self.mode!r}")
        if self.mode == "split" and (self.num_blocks < 1 or self.num_envs % self.num_blocks):
            bad(f"num_envs ({self.num_envs}) must be a multiple of num_blocks ({self.num_blocks})")
        if not 0.0 <= self.utility_gamma <= 1.0:
            bad(f"utility_gamma must be in [0, 1], got {self.utility_gamma}")
        if self.bank not in ("stock", "batched"):
            bad(f"bank must be 'stock' or 'batched', got {self.bank!r}")
        if self.ppo.num_steps_per_env < 1 or self.ppo.num_mini_batches < 1:
            bad("ppo.num_steps_per_env and ppo.num_mini_batches must be >= 1")
        if self.generator not in ("none", "parametric", "llm"):
            bad(f"generator must be 'none', 'parametric' or 'llm', got {self.generator!r}")
        if self.rounds < 1:
            bad(f"rounds must be >= 1, got {self.rounds}")
        if self.rounds > 1 and self.generator == "none":
            bad("rounds > 1 needs --generator parametric or llm (new candidate sets must come from somewhere)")
        if self.generator != "none" and self.baseline != "none":
            bad(f"--generator {self.generator} makes new candidate sets; it cannot run with --baseline {self.baseline}")

    @property
    def steps_per_selection(self) -> int:
        return self.iters_per_step or max(1, self.n_iters // 100)

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> OrsoConfig:
        d = dict(d)
        ppo = d.pop("ppo", {})
        if "hidden_dims" in ppo:
            ppo["hidden_dims"] = tuple(ppo["hidden_dims"])
        llm = d.pop("llm", {})
        return OrsoConfig(**d, ppo=PPOConfig(**ppo), llm=LLMConfig(**llm))


@dataclass
class ArmStats:
    """What the loop knows about one arm (host side, a few numbers per iteration)."""

    name: str
    env_steps: int = 0
    iterations: float = 0.0
    """PPO iterations in units of full-batch iterations (a split-mode arm on 1/8 of the slots adds 1/8)."""
    pulls: int = 0
    quarantined: str | None = None
    curve: list[tuple[int, float]] = field(default_factory=list)
    """(total env steps of the run, cs) after every iteration the arm had slots."""
    recent: deque = field(default_factory=lambda: deque(maxlen=256))
    """(sum, count) of the task metric of the episodes that ended in each recent iteration."""
    last_utility: float = float("nan")
    utilities: list[float] = field(default_factory=list)
    """Finite utility (wacs) of every selection step the arm took part in: its learning curve for the
    regret trigger (rounds.py)."""


class Orso:
    """An ORSO run. ``Orso(cfg).run()``; ``Orso.resume(run_dir).run()`` continues a killed run."""

    def __init__(self, cfg: OrsoConfig, run_dir: RunDir | None = None, resuming: bool = False,
                 start_round: int = 0):
        cfg.validate()
        self.cfg = cfg
        self.task = get_task(cfg.task)
        if run_dir is None:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            name = cfg.baseline if cfg.baseline != "none" else f"{cfg.selector}-{cfg.mode}"
            run_dir = RunDir(Path(cfg.run_dir or f"runs/{self.task.name}-{name}-{stamp}"))
        self.rd = run_dir.create()
        if not resuming:
            if self.rd.config.exists():
                raise FileExistsError(f"{self.rd.path} already holds a run; use --resume or another --run-dir")
            atomic_write_json(self.rd.config, cfg.to_dict())

        if cfg.generator == "llm" and cfg.rounds > 1 and not resuming:
            from orso_warp.generate.llm import ChatClient, LLMError

            try:  # a missing key or bad URL must fail now, not hours into the run
                ChatClient(cfg.llm)
            except LLMError as e:
                raise ValueError(f"--generator llm: {e}") from None

        torch.manual_seed(cfg.seed)
        self.round = start_round
        """Index of the current candidate set (0: the set the run started with)."""
        self.generation_attempts = start_round
        """New sets tried so far, failed ones included (at most rounds - 1)."""
        self.prev_best: dict | None = None
        """Best arm of the earlier rounds (see ``best_overall``); None in round 0."""
        self.round_events: list[dict] = []
        """One entry per generation attempt: trigger, outcome, new candidates or the error."""
        self._pending_events: list[dict] = []
        self.candidates = self._load_candidates(resuming) if start_round == 0 else self._load_round(start_round)
        self.K = len(self.candidates)

        self.env = OrsoEnv(self.task, EnvConfig(num_envs=cfg.num_envs, device=cfg.device, seed=cfg.seed))
        self.device = self.env.device
        self.guards = [GuardedReward(c, self.device) for c in self.candidates]
        self.bank = self._make_bank()
        self.selector = self._make_selector()
        self.arms = [ArmStats(c.name) for c in self.candidates]
        self._mark_unused_arms()

        # Per-iteration task-metric aggregation on the device: sums/counts per arm via slot_arm.
        n = cfg.num_envs
        self.slot_arm = torch.full((n,), -1, dtype=torch.long, device=self.device)
        self._metric_sum = torch.zeros(self.K + 1, device=self.device)  # last entry: unassigned slots
        self._metric_cnt = torch.zeros(self.K + 1, device=self.device)
        self._len_sum = torch.zeros(self.K + 1, device=self.device)
        self.saved_env_states: dict[int, dict[str, torch.Tensor]] = {}
        self.active_single: int | None = None
        self.obs = self.env.get_observations()

        steps_per_iter = cfg.num_envs * cfg.ppo.num_steps_per_env
        self.budget_env_steps = int(cfg.budget * cfg.n_iters * steps_per_iter)
        self.step_env_steps = cfg.steps_per_selection * steps_per_iter
        self.total_env_steps = 0
        self.step_index = 0
        self.wall_time = 0.0
        self.history: list[dict] = []
        self._tb = None

    # -- construction ---------------------------------------------------------------------------
    def _load_candidates(self, resuming: bool) -> list[RewardCandidate]:
        """Read the candidate set, validate every candidate by rejection sampling, keep the valid ones."""
        cfg, task = self.cfg, self.task
        if resuming:  # the run's own copies: the same code as when it started
            files = candidate_files(self.rd.candidates)
            order = json.loads((self.rd.candidates / "validation.json").read_text())["valid"]
            codes = {p.stem: p.read_text() for p in files}
            codes = {name: codes[name] for name in order}
        elif cfg.baseline == "human":
            codes = {"human": task.human_reward.read_text()}
        elif cfg.baseline == "metric":
            codes = {"task_metric": metric_candidate_code(task)}
        else:
            folder = Path(cfg.candidates) if cfg.candidates else task.candidates_dir
            if folder is None:
                raise CandidateError(f"task {task.name!r} ships no candidate set; pass --candidates DIR")
            codes = {p.stem: p.read_text() for p in candidate_files(folder)}
            if (folder / "candidates.json").is_file() and not resuming:  # generator manifest: params for rounds
                shutil.copyfile(folder / "candidates.json", self.rd.candidates / "candidates.json")
        report = validate_candidates(
            codes,
            task,
            workdir=self.rd.path / "validation",
            num_envs=cfg.validation_envs,
            steps=cfg.validation_steps,
        )
        if not resuming:
            for name, code in codes.items():
                sub = self.rd.candidates if name not in report.rejected else self.rd.candidates / "rejected"
                sub.mkdir(exist_ok=True)
                (sub / f"{name}.py").write_text(code)
            atomic_write_json(
                self.rd.candidates / "validation.json",
                {"valid": [c.name for c in report.valid], "rejected": report.rejected},
            )
        for name, reason in report.rejected.items():
            log.warning("candidate %s rejected: %s", name, reason)
        if not report.valid:
            lines = "\n".join(f"  {n}: {r}" for n, r in report.rejected.items())
            raise CandidateError(f"no valid reward candidate among {len(codes)}:\n{lines}")
        return report.valid

    def _load_round(self, r: int) -> list[RewardCandidate]:
        """Resume inside round r > 0: its candidate set, re-read from its folder (validated when built)."""
        folder = rounds.candidates_dir(self.rd, r)
        info = json.loads((folder / "validation.json").read_text())
        cands = [candidate_from_code((folder / f"{n}.py").read_text(), n, str(folder / f"{n}.py"))
                 for n in info["valid"]]
        return self._pad(cands, int(info["num_arms"]))

    @staticmethod
    def _pad(cands: list[RewardCandidate], num_arms: int) -> list[RewardCandidate]:
        """A new set with fewer valid candidates than arms: the extra arms hold a placeholder and are retired."""
        def zero(state):
            return torch.zeros(state["actions"].shape[0], device=state["actions"].device), {}

        return cands + [RewardCandidate(f"unused{k}", "", zero, "no candidate") for k in range(len(cands), num_arms)]

    def _mark_unused_arms(self) -> None:
        for k, c in enumerate(self.candidates):
            if c.source == "no candidate":
                self.arms[k].quarantined = f"no valid candidate for this arm in round {self.round}"
                self.selector.retire(k)

    def _make_bank(self) -> ArmBank:
        if self.cfg.bank == "batched":
            from orso_warp.batched_bank import BatchedArmBank

            return BatchedArmBank(self.K, self.obs_template(), self.env.num_actions, self.cfg.ppo, self.device)
        return StockArmBank(self.K, self.obs_template(), self.env.num_actions, self.cfg.ppo, self.device)

    def obs_template(self):
        return self.env.get_observations()

    def _make_selector(self) -> Selector:
        kwargs = dict(self.cfg.selector_args)
        if self.cfg.selector == "naive" and "steps_per_arm" not in kwargs:
            # Eureka-style: each candidate gets one full training (n_iters) before the next.
            blocks = self.cfg.num_blocks if self.cfg.mode == "split" else 1
            kwargs["steps_per_arm"] = math.ceil(self.cfg.n_iters / self.cfg.steps_per_selection) * blocks
        return make_selector(self.cfg.selector, self.K, seed=self.cfg.seed + self.round, **kwargs)

    # -- allocation -------------------------------------------------------------------------------
    def _choose_blocks(self) -> np.ndarray:
        """Blocks per arm for the next step (single mode: one block = the whole batch)."""
        blocks = self.cfg.num_blocks if self.cfg.mode == "split" else 1
        pending = np.zeros(self.K, dtype=np.int64)
        for _ in range(blocks):
            pending[self.selector.select(pending if self.cfg.mode == "split" else None)] += 1
        return pending

    def _apply_allocation(self, blocks: np.ndarray) -> list[slice | None]:
        """Bind slots to arms: contiguous blocks in arm order; set rewards, bank slices and env state."""
        n = self.cfg.num_envs
        block = n // int(blocks.sum())
        slices: list[slice | None] = [None] * self.K
        start = 0
        new_slot_arm = torch.empty(n, dtype=torch.long, device=self.device)
        for k in range(self.K):
            if blocks[k] > 0:
                stop = start + int(blocks[k]) * block
                slices[k] = slice(start, stop)
                new_slot_arm[start:stop] = k
                start = stop
        if self.cfg.mode == "single":
            (arm,) = np.flatnonzero(blocks)
            self._switch_single(int(arm))
        else:
            changed = new_slot_arm != self.slot_arm
            self.obs = self.env.reset_worlds(changed)  # a slot that changes arm starts a new episode
        self.slot_arm.copy_(new_slot_arm)
        self.env.set_reward_slots(
            [RewardSlot(sl, self.guards[k], self.candidates[k].name) for k, sl in enumerate(slices) if sl is not None]
        )
        self.bank.set_allocation(slices)
        return slices

    def _switch_single(self, arm: int) -> None:
        """Single mode: park the current arm's worlds, bring back the chosen arm's (or fresh ones)."""
        if self.active_single == arm:
            return
        if self.active_single is not None:
            self.saved_env_states[self.active_single] = self.env.get_state()
        if arm in self.saved_env_states:
            self.env.set_state(self.saved_env_states.pop(arm))
            self.obs = self.env.get_observations()
        else:
            self.obs = self.env.reset_all()
        self.active_single = arm

    # -- one PPO iteration --------------------------------------------------------------------------
    def _iteration(self) -> dict[int, dict[str, float]]:
        """num_steps_per_env env steps of every arm with slots, then their PPO updates."""
        env, bank = self.env, self.bank
        self._metric_sum.zero_()
        self._metric_cnt.zero_()
        self._len_sum.zero_()
        idx = torch.where(self.slot_arm >= 0, self.slot_arm, self.K)
        with torch.inference_mode():
            for _ in range(self.cfg.ppo.num_steps_per_env):
                actions = bank.act(self.obs)
                self.obs, rew, dones, extras = env.step(actions)
                bank.process_env_step(self.obs, rew, dones, extras)
                ended = ~torch.isnan(extras["episode_metric"])
                self._metric_sum.index_add_(0, idx, torch.where(ended, extras["episode_metric"], 0.0))
                self._metric_cnt.index_add_(0, idx, ended.float())
                self._len_sum.index_add_(0, idx, extras["episode_length"].float())
            bank.compute_returns(self.obs)
        return bank.update()

    def _partial_metric(self) -> torch.Tensor:
        """(K+1,) mean task metric of each arm's episodes in progress (used before any episode ends)."""
        env = self.env
        if self.task.metric_reduction == "mean":
            m = env.metric_sum / env.episode_length_buf.clamp(min=1)
        else:
            m = env.metric_sum
        idx = torch.where(self.slot_arm >= 0, self.slot_arm, self.K)
        s = torch.zeros(self.K + 1, device=self.device).index_add_(0, idx, m)
        c = torch.zeros(self.K + 1, device=self.device).index_add_(0, idx, torch.ones_like(m))
        return s / c.clamp(min=1)

    def _cs(self, arm: int, s: float, c: float, partial: float) -> float:
        """cs_j: mean task metric over the arm's recent episodes (a window of whole iterations)."""
        st = self.arms[arm]
        if c > 0:
            st.recent.append((s, c))
        tot_s = tot_c = 0.0
        for rs, rc in reversed(st.recent):
            tot_s, tot_c = tot_s + rs, tot_c + rc
            if tot_c >= self.cfg.metric_window:
                break
        return tot_s / tot_c if tot_c > 0 else partial

    # -- the loop ---------------------------------------------------------------------------------
    def run(self) -> dict:
        from orso_warp.progress import RunProgress

        cfg = self.cfg
        progress = RunProgress(self, enabled=cfg.progress)
        with progress:
            while self.total_env_steps < self.budget_env_steps:
                self._maybe_new_round()
                if all(a.quarantined for a in self.arms):
                    log.error("every arm is quarantined; stopping")
                    break
                t0 = time.perf_counter()
                row = self._selection_step()
                self.wall_time += time.perf_counter() - t0
                row["wall_time"] = self.wall_time
                if self._pending_events:  # generation attempts made right before this step
                    row["generation"] = self._pending_events
                    self._pending_events = []
                self.history.append(row)
                self.rd.append_history(row)
                self._checkpoint()
                self._write_timeline()
                progress.update(row)
        return self.finish()

    def _selection_step(self) -> dict:
        cfg = self.cfg
        blocks = self._choose_blocks()
        slices = self._apply_allocation(blocks)
        active = [k for k, sl in enumerate(slices) if sl is not None]
        cs: dict[int, list[float]] = {k: [] for k in active}
        losses: dict[int, dict[str, float]] = {}
        components: dict[int, dict[str, float]] = {}
        for _ in range(cfg.steps_per_selection):
            losses = self._iteration()
            iter_steps = cfg.num_envs * cfg.ppo.num_steps_per_env
            self.total_env_steps += iter_steps
            # One transfer per iteration: episode metric sums/counts/lengths and partial metrics.
            host = torch.stack([self._metric_sum, self._metric_cnt, self._len_sum, self._partial_metric()]).tolist()
            for k in active:
                st = self.arms[k]
                n_slots = slices[k].stop - slices[k].start
                st.env_steps += n_slots * cfg.ppo.num_steps_per_env
                st.iterations += n_slots / cfg.num_envs
                value = self._cs(k, host[0][k], host[1][k], host[3][k])
                cs[k].append(value)
                st.curve.append((self.total_env_steps, value))
                components[k] = self.guards[k].pop_component_means()
                if host[1][k] > 0:
                    components[k]["episode_length"] = host[2][k] / host[1][k]
                self._tb_log(k, value, losses.get(k, {}), components[k])
            for k in active:  # quarantine a reward that started failing; its slots go back next step
                failure = self.guards[k].failure()
                if failure and not self.arms[k].quarantined:
                    self.arms[k].quarantined = failure
                    log.error("arm %d (%s) quarantined: %s", k, self.arms[k].name, failure)
            if any(self.arms[k].quarantined for k in active):
                break

        utilities: dict[int, float] = {}
        for k in active:
            st = self.arms[k]
            st.pulls += int(blocks[k])
            if st.quarantined:
                utilities[k] = -math.inf
                self.selector.update(k, -math.inf, pulls=int(blocks[k]))
                continue
            u = weighted_step_utility(cs[k], cfg.utility_gamma)
            utilities[k] = u
            st.last_utility = u
            if math.isfinite(u):
                st.utilities.append(u)
            self.selector.update(k, u, pulls=int(blocks[k]))
        row = {
            "step": self.step_index,
            "round": self.round,
            "env_steps": self.total_env_steps,
            "allocation": [int(b) for b in blocks],
            "slots": [0 if sl is None else sl.stop - sl.start for sl in slices],
            "utility": [utilities.get(k, None) for k in range(self.K)],
            "arm_env_steps": [a.env_steps for a in self.arms],
            "quarantined": [a.quarantined for a in self.arms],
            "selector": json_safe(self.selector.state()),
            "losses": {str(k): v for k, v in losses.items()},
            "components": {str(k): v for k, v in components.items()},
        }
        self.step_index += 1
        return row

    # -- iterative improvement: new candidate sets --------------------------------------------------
    def _maybe_new_round(self) -> None:
        """Start a new candidate set when the current one is done and rounds (and budget) remain."""
        cfg = self.cfg
        if cfg.generator == "none" or self.generation_attempts >= cfg.rounds - 1:
            return
        if self.total_env_steps >= self.budget_env_steps:
            return
        best_utilities = self.prev_best["utilities"] if self.prev_best else None
        reason = rounds.round_trigger(self.arms, cfg.n_iters, best_utilities, every_arm=cfg.selector == "naive")
        if reason is not None:
            self._new_round(reason)

    def _new_round(self, reason: str) -> None:
        """Generate round r + 1's set; on success replace every arm, on failure keep the current set.

        Every attempt uses one of the rounds - 1 regenerations and is checkpointed with its outcome,
        so a resumed run neither repeats it nor loses it.
        """
        r = self.round + 1
        self.generation_attempts += 1
        best = self.best_overall()
        event = {"round": r, "step": self.step_index, "env_steps": self.total_env_steps, "trigger": reason,
                 "generator": self.cfg.generator,
                 "best": {"name": best["name"], "round": best["round"], "estimate": best["estimate"]}}
        log.info("round %d: trigger %s at step %d; generating %d %s candidates (best so far: %s, round %d)",
                 r, reason, self.step_index, self.K, self.cfg.generator, best["name"], best["round"])
        t0 = time.perf_counter()
        try:
            new = self._generate_set(r, best)
            if not new.candidates:
                lines = "; ".join(f"{n}: {why}" for n, why in new.rejected.items()) or "no samples"
                raise CandidateError(f"no valid candidate among {len(new.codes)} generated ({lines})")
        except Exception as e:  # an LLM outage or a bad set must not end a long run: keep the current set
            event |= {"status": "failed", "error": f"{type(e).__name__}: {e}",
                      "seconds": time.perf_counter() - t0}
            log.error("round %d: candidate generation failed (%s: %s); continuing with the current set "
                      "(round %d)", r, type(e).__name__, e, self.round)
            self.round_events.append(event)
            self._pending_events.append(event)
            self._checkpoint()
            return
        if best["round"] == self.round:  # the best so far is an arm that is about to be replaced
            self._save_best(best)
        self.prev_best = best
        rounds.write_round(rounds.candidates_dir(self.rd, r), new, self.K, best)
        valid = [candidate_from_code(c.code, c.name, str(rounds.candidates_dir(self.rd, r) / f"{c.name}.py"))
                 for c in new.candidates]
        self._install_set(r, self._pad(valid, self.K))
        event |= {"status": "ok", "seconds": time.perf_counter() - t0,
                  "candidates": [c.name for c in new.candidates],
                  "roles": {c.name: new.roles.get(c.name) for c in new.candidates},
                  "rejected": new.rejected, "note": new.note}
        log.info("round %d: %d candidates (%s), %d rejected", r, len(new.candidates),
                 ", ".join(c.name for c in new.candidates), len(new.rejected))
        self.round_events.append(event)
        self._pending_events.append(event)
        self._checkpoint()

    def _generate_set(self, r: int, best: dict) -> rounds.NewSet:
        cfg = self.cfg
        validate = validator_for(self.task, self.rd.path / "validation", num_envs=cfg.validation_envs,
                                 steps=cfg.validation_steps)
        if cfg.generator == "parametric":
            parent = None
            if best.get("params"):
                from orso_warp.generate import Candidate

                parent = Candidate(best["name"], best["code"], dict(best["params"]), "parametric")
            offset = r * 10 ** max(2, len(str(self.K - 1)))  # unique names across rounds: cartpole_p100, ...
            return rounds.build_parametric_set(self.task, self.K, cfg.seed + 1000 * r, parent, validate, offset)
        from orso_warp.generate.llm import LLMGenerator

        gen = LLMGenerator(self.task, cfg.llm, self.rd.path / "llm_log", validate)
        return rounds.build_llm_set(gen, self.K, best["code"], rounds.feedback_for(best, self.history))

    def _install_set(self, r: int, cands: list[RewardCandidate]) -> None:
        """Round r's set replaces the arms: new guards, fresh learners, selector, stats and env slots."""
        self.round = r
        self.candidates = cands
        self.guards = [GuardedReward(c, self.device) for c in cands]
        for k in range(self.K):
            self.bank.reset_arm(k)
        self.selector = self._make_selector()
        self.arms = [ArmStats(c.name) for c in cands]
        self._mark_unused_arms()
        self.saved_env_states = {}
        self.active_single = None
        self.slot_arm.fill_(-1)
        self.obs = self.env.reset_all()

    def _candidate_params(self, k: int) -> dict | None:
        entry = rounds.manifest_entry(rounds.candidates_dir(self.rd, self.round), self.candidates[k].name)
        if entry and entry.get("origin") == "parametric" and entry.get("params"):
            return dict(entry["params"])
        return None

    def _current_best(self) -> dict:
        """The current set's best arm (the selector's, see ``best_arm``) as a best-so-far record."""
        k = self.best_arm()
        st = self.arms[k]
        sel = self.selector.state()
        mean = float(sel["mean"][k]) if sel["count"][k] > 0 else -math.inf
        curve = [v for _, v in st.curve]
        return {
            "round": self.round, "arm": k, "name": st.name, "code": self.candidates[k].code,
            "estimate": mean if math.isfinite(mean) else -math.inf,
            "last_utility": st.last_utility, "score_max": max(curve) if curve else None,
            "utilities": list(st.utilities), "curve": curve, "params": self._candidate_params(k),
            "env_steps": st.env_steps, "checkpoint": None,
        }  # fmt: skip

    def best_overall(self) -> dict:
        """Best arm over every round so far: the current set's best unless an earlier round's best
        has a higher selector estimate (ties keep the earlier one)."""
        cur = self._current_best()
        if self.prev_best is None or cur["estimate"] > self.prev_best["estimate"]:
            return cur
        return self.prev_best

    def _save_best(self, best: dict) -> None:
        """Copy a live arm's checkpoint and code to RUN_DIR/best/ (the record then points there)."""
        folder = rounds.best_dir(self.rd)
        folder.mkdir(exist_ok=True)
        tag = f"round{best['round']}_{best['arm']}_{best['name']}"
        atomic_torch_save(folder / f"{tag}.pt", self._arm_checkpoint(best["arm"]))
        (folder / f"{tag}.py").write_text(best["code"])
        best["checkpoint"] = f"best/{tag}.pt"
        info = {k: v for k, v in best.items() if k not in ("utilities", "curve")}
        atomic_write_json(folder / "best.json", json_safe(info))

    # -- logging, checkpoints, outputs ----------------------------------------------------------------
    def _tb_log(self, arm: int, cs: float, losses: dict, comps: dict) -> None:
        if self._tb is None:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(str(self.rd.tb))
        name = f"arm{arm}_{self.arms[arm].name}"
        step = self.total_env_steps
        self._tb.add_scalar(f"task_metric/{name}", cs, step)
        for key, v in losses.items():
            self._tb.add_scalar(f"loss/{name}/{key}", v, step)
        for key, v in comps.items():
            self._tb.add_scalar(f"reward/{name}/{key}", v, step)

    def _checkpoint(self) -> None:
        """Everything needed to continue after this step exactly as if never interrupted."""
        cpu = lambda d: {k: v.cpu() for k, v in d.items()}  # noqa: E731
        state = {
            "step_index": self.step_index,
            "total_env_steps": self.total_env_steps,
            "wall_time": self.wall_time,
            "selector": self.selector.state_dict(),
            "arms": [asdict(a) | {"recent": list(a.recent)} for a in self.arms],
            "bank": [self.bank.arm_state_dict(k) for k in range(self.K)],
            "env_state": cpu(self.env.get_state()),
            "env_generator": self.env.generator.get_state(),
            "saved_env_states": {k: cpu(v) for k, v in self.saved_env_states.items()},
            "active_single": self.active_single,
            "slot_arm": self.slot_arm.cpu(),
            "guard_errors": [g.error for g in self.guards],
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state_all() if self.device.type == "cuda" else None,
            "round": self.round,
            "generation_attempts": self.generation_attempts,
            "prev_best": self.prev_best,
            "round_events": self.round_events,
            "pending_events": self._pending_events,
        }
        atomic_torch_save(self.rd.state, state)
        for k in range(self.K):
            if self.candidates[k].source == "no candidate":
                continue
            path = rounds.arm_checkpoint(self.rd, k, self.arms[k].name, self.round)
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_torch_save(path, self._arm_checkpoint(k))

    def _arm_checkpoint(self, k: int) -> dict:
        """Arm k's rsl-rl checkpoint (loadable by rsl-rl's own modules) plus where it stands in the run."""
        return self.bank.arm_state_dict(k) | {"iter": self.arms[k].iterations, "reward_name": self.arms[k].name,
                                              "round": self.round}

    def _restore(self, state: dict) -> None:
        dev = self.device
        self.step_index = state["step_index"]
        self.total_env_steps = state["total_env_steps"]
        self.wall_time = state["wall_time"]
        self.selector.load_state_dict(state["selector"])
        for k, a in enumerate(state["arms"]):
            recent = deque(a.pop("recent"), maxlen=256)
            self.arms[k] = ArmStats(**{**a, "curve": [tuple(c) for c in a["curve"]]})
            self.arms[k].recent = recent
        for k, sd in enumerate(state["bank"]):
            self.bank.load_arm_state_dict(k, sd)
        self.env.set_state({k: v.to(dev) for k, v in state["env_state"].items()})
        self.env.generator.set_state(state["env_generator"])
        self.saved_env_states = {
            int(k): {n: t.to(dev) for n, t in v.items()} for k, v in state["saved_env_states"].items()
        }
        self.active_single = state["active_single"]
        self.slot_arm.copy_(state["slot_arm"].to(dev))
        for g, err in zip(self.guards, state["guard_errors"]):
            g.error = err
        torch.set_rng_state(state["torch_rng"])
        if state["cuda_rng"] is not None:
            torch.cuda.set_rng_state_all(state["cuda_rng"])
        self.obs = self.env.get_observations()
        self.generation_attempts = state.get("generation_attempts", 0)
        self.prev_best = state.get("prev_best")
        self.round_events = list(state.get("round_events", []))
        self._pending_events = list(state.get("pending_events", []))
        self.history = self.rd.truncate_history(self.step_index)

    @classmethod
    def resume(cls, run_dir: str | Path, **overrides) -> Orso:
        """Continue a run from its last completed selection step (a kill mid-step loses only that step)."""
        rd = RunDir(run_dir)
        if not rd.exists():
            raise FileNotFoundError(f"no run to resume in {run_dir} (config.json missing)")
        cfg = OrsoConfig.from_dict(json.loads(rd.config.read_text()) | overrides)
        state = torch.load(rd.state, weights_only=False) if rd.state.is_file() else None
        # The current candidate set is re-read from its round's folder (round 0: candidates/).
        run = cls(cfg, rd, resuming=True, start_round=state.get("round", 0) if state else 0)
        if state is not None:
            run._restore(state)
        else:
            rd.truncate_history(0)
        return run

    def _write_timeline(self) -> None:
        from orso_warp.mcap_log import write_timeline

        records = [
            {k: r[k] for k in ("step", "env_steps", "allocation", "slots", "utility", "selector")}
            | {"round": r.get("round", 0)}
            | {"estimates": r["selector"].get("mean"), "pulls": r["selector"].get("pulls")}
            for r in self.history
        ]
        write_timeline(self.rd.timeline, json_safe(records), metadata={"task": self.task.name, "selector": self.cfg.selector})

    def best_arm(self) -> int:
        best = self.selector.best_arm()
        if best is None:  # nothing finite yet: the arm with the highest last utility, else arm 0
            finite = [(a.last_utility, k) for k, a in enumerate(self.arms) if math.isfinite(a.last_utility)]
            best = max(finite)[1] if finite else 0
        return int(best)

    def finish(self) -> dict:
        best = self.best_overall()  # over every round; the current set's own best when rounds == 1
        if best["round"] == self.round:
            self._save_best(best)
        summary = {
            "task": self.task.name,
            "metric": self.task.metric_doc,
            "selector": self.cfg.selector,
            "mode": self.cfg.mode,
            "baseline": self.cfg.baseline,
            "best_arm": best["arm"],
            "best_candidate": best["name"],
            "best_round": best["round"],
            "best_estimate": best["estimate"],
            "best_checkpoint": best["checkpoint"],
            "task_score": best["last_utility"],
            "task_score_max": best["score_max"],
            "round": self.round,
            "generation": self.round_events,
            "env_steps": self.total_env_steps,
            "budget_env_steps": self.budget_env_steps,
            "wall_time_s": self.wall_time,
            "selection_steps": self.step_index,
            "arms": [
                {"name": a.name, "pulls": a.pulls, "env_steps": a.env_steps, "last_utility": a.last_utility,
                 "quarantined": a.quarantined}
                for a in self.arms
            ],
        }
        summary.update(human_normalised(summary["task_score"], self.cfg.human_run, self.cfg.sparse_run))
        atomic_write_json(self.rd.summary, json_safe(summary))
        from orso_warp.plots import plot_run

        plot_run(self.rd, self.arms, self.history)
        if self._tb is not None:
            self._tb.close()
        if self.cfg.record_episodes > 0:
            from orso_warp.record import record_arm, record_checkpoint

            if best["round"] == self.round:
                record_arm(self, best["arm"], self.cfg.record_episodes)
            else:  # the overall best is an arm of an earlier round: replay its saved checkpoint
                record_checkpoint(self.rd, best, self.cfg.record_episodes, device=self.cfg.device,
                                  seed=self.cfg.seed + 1)
        return summary

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
        shutil.rmtree(self.rd.path / "validation" / "tmp", ignore_errors=True)


def human_normalised(score: float, human_run: str | None, sparse_run: str | None) -> dict:
    """(score - sparse) / |human - sparse| from the summaries of the two baseline runs."""
    if not human_run or not sparse_run:
        return {}
    human = json.loads((Path(human_run) / "summary.json").read_text())["task_score"]
    sparse = json.loads((Path(sparse_run) / "summary.json").read_text())["task_score"]
    if human is None or sparse is None or human == sparse:
        return {"human_score": human, "sparse_score": sparse, "human_normalised_score": None}
    return {
        "human_score": human,
        "sparse_score": sparse,
        "human_normalised_score": (score - sparse) / abs(human - sparse),
    }
