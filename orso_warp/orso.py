"""The ORSO loop: K reward candidates, K PPO arms on one env batch, a bandit giving out the slots.

``Orso.run`` reads like rsl-rl's ``OnPolicyRunner.learn``: while budget is left, one *selection step*
-- the selector hands out blocks of env slots (``SlotAllocator``), every arm with slots runs N PPO
iterations (``RolloutCollector`` + the arm bank), each arm's step utility comes from the task metric
of its own episodes, never its reward (``utility.py``), the selector learns it, and the step is logged
(``RunLogger``) and checkpointed. The parts, one job each:

- ``config.py``      every knob (``OrsoConfig``)
- ``arm_set.py``     the candidates, their guards and per-arm stats; quarantine; one loader per set
- ``slots.py``       blocks -> slot ranges; parked sim states in ``single`` mode, resets in ``split``
- ``collector.py``   the rollout and the per-arm task-metric sums on the device
- ``utility.py``     cs_j (episode window) and wacs (weighted step utility)
- ``rounds.py``      new candidate sets inside a run and the best so far
- ``run_logger.py``  history, TensorBoard, timeline, plot; ``summary.py`` the run's end and summary.json
- ``arms.py`` / ``batched_bank.py``  the K PPO learners; ``selectors.py`` the bandits

Checkpointing is the composition of the parts' ``state_dict``s (``state_dict`` / ``load_state_dict``),
written checked (``checkpoint.py``) into a run folder one process holds at a time (``run_dir.py``);
``run_state.py`` holds what is saved and reads a run back.
Under torchrun one run spans several processes (``distributed.py``): every rank simulates its own
worlds and holds every arm; rank 0 alone holds, reads and writes the run folder.
"""

from __future__ import annotations

import logging
import math
import shutil
import time
from pathlib import Path

import numpy as np
import torch

from orso_warp import checkpoint, distributed, sandbox
from orso_warp.arm_set import ArmSet, first_set_codes, load_first_set, load_round, shared_set
from orso_warp.arms import ArmBank, StockArmBank
from orso_warp.candidates import RewardCandidate, check_integrity
from orso_warp.collector import RolloutCollector
from orso_warp.config import OrsoConfig
from orso_warp.env import EnvConfig, OrsoEnv, RewardSlot
from orso_warp.provenance import provenance
from orso_warp.rounds import Rounds
from orso_warp.run_dir import RunDir, RunLock, atomic_write_json, file_identity, json_safe
from orso_warp.run_logger import RunLogger, attach_run_log, human_normalised, logged_failure
from orso_warp.run_state import does_not_fit, load_run_state, read_for_resume, run_state_dict, save_run
from orso_warp.selectors import Selector, make_selector, weighted_step_utility
from orso_warp.sim import warp_device
from orso_warp.slots import SlotAllocator
from orso_warp.stop import StopSignals
from orso_warp.summary import finish_run
from orso_warp.task import get_task
from orso_warp.task_copy import copy_task
from orso_warp.utility import MetricWindow

log = logging.getLogger(__name__)


class Orso:
    """An ORSO run. ``Orso(cfg).run()``; ``Orso.resume(run_dir).run()`` continues a killed run."""

    def __init__(self, cfg: OrsoConfig, run_dir: RunDir | None = None, resuming: bool = False, start_round: int = 0,
                 lock: RunLock | None = None):
        # Inputs that can be checked without the folder are checked before it is touched.
        cfg.validate()
        distributed.init_from_env()  # under torchrun: join the other processes (a no-op otherwise)
        self.world_size = distributed.world_size()
        self.task = get_task(cfg.task)
        # (the device's defaults decided now, so the folder's config.json says what runs)
        self.cfg = cfg = cfg.for_task(self.task).for_device(warp_device(distributed.local_device(cfg.device)))
        make_selector(cfg.selector, 1, metric_range=self.task.metric_range, **cfg.selector_args)  # name, constants
        if cfg.generator == "llm" and cfg.rounds > 1 and not resuming:
            from orso_warp.generate.llm import ChatClient, LLMError

            try:  # a missing key or bad URL must fail now, not hours into the run
                ChatClient(cfg.llm)
            except LLMError as e:
                raise ValueError(f"--generator llm: {e}") from None
        # A new run's candidates are read now (rank 0's files): a missing or empty folder leaves no run folder.
        self._first_codes = None if resuming else distributed.from_rank0(lambda: first_set_codes(cfg, self.task))
        if run_dir is None:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            name = cfg.baseline if cfg.baseline != "none" else f"{cfg.selector}-{cfg.mode}"
            run_dir = RunDir(Path(cfg.run_dir or f"runs/{self.task.name}-{name}-{stamp}"))
        self.rd = run_dir
        if not resuming:  # (``resume`` claimed the folder to read it: ``lock``, None on ranks other than 0)
            held: list[RunLock] = []  # the folder is rank 0's alone; a refusal (busy, a run there) ends every rank
            distributed.from_rank0(lambda: held.append(run_dir.claim("train", new=True)))
            lock = held[0] if held else None
        self._lock = lock
        self._log_handler: logging.Handler | None = None
        try:
            self._start(resuming, start_round)
        except BaseException:
            self._release()
            raise

    def _start(self, resuming: bool, start_round: int) -> None:
        """Build the run in its claimed folder; a new run's start-up ends with its first checkpoint and
        the ``started`` marker, so a folder without the marker was never a run (and may start again)."""
        cfg = self.cfg
        self._log_handler = attach_run_log(self.rd) if distributed.is_rank0() else None
        if not resuming:
            distributed.from_rank0(self._write_config)
        torch.manual_seed(cfg.seed)
        self.rounds = Rounds(start_round)
        cands = shared_set(lambda: load_first_set(cfg, self.task, self.rd, resuming, self._first_codes) if start_round == 0
                           else load_round(self.rd, start_round))
        self.K = len(cands)
        self.env = OrsoEnv(self.task, EnvConfig(num_envs=cfg.num_envs, device=distributed.local_device(cfg.device),
                                                seed=distributed.rank_seed(cfg.seed)))
        self.device = self.env.device
        if not resuming and distributed.is_rank0():
            atomic_write_json(self.rd.provenance, provenance(str(self.device)) | {"world_size": self.world_size})
        self.arms = ArmSet(cands, self.device, self._new_window, start_round, cfg.reward_compile)
        self.bank = self._make_bank()
        distributed.seed_rank_streams(cfg.seed)  # the same initial weights on every rank, then each its own noise
        self.selector = self._make_selector()
        self.slots = SlotAllocator(self.env, self.K, cfg.mode, cfg.num_blocks)
        self.collector = RolloutCollector(self.env, self.K, cfg.ppo.num_steps_per_env, fused=cfg.fused_rollout)
        self.log = RunLogger(self.rd, self.task.name, cfg.selector, write=distributed.is_rank0())
        self.obs = self.env.get_observations()

        self.iter_env_steps = self.world_size * cfg.num_envs * cfg.ppo.num_steps_per_env  # every rank's worlds
        self.budget_env_steps = int(cfg.budget * cfg.n_iters * self.iter_env_steps)
        self.total_env_steps = 0
        self.step_index = 0
        self.wall_time = 0.0
        self.saved_steps = 0
        """Selection steps the checkpoint on disk (state.pt) covers."""
        self.saving: tuple[int, tuple[int, int] | None] | None = None
        """While state.pt is being replaced: the steps the new one covers and the old file's identity."""
        self.unsaved_arms = set(range(self.K))
        """Arms whose rsl-rl checkpoint is older than their learner (only they are rewritten by ``save``)."""
        if not resuming:
            state = self.state_dict()  # every rank: it gathers their own parts
            if distributed.is_rank0():
                checkpoint.save(self.rd.state, state)
                self.rd.mark_started()

    def _write_config(self) -> None:  # (the folder was claimed: a started run there was refused)
        atomic_write_json(self.rd.config, self.cfg.to_dict() | copy_task(self.rd.path, self.task, self.cfg.task))

    def _new_window(self) -> MetricWindow:
        cfg = self.cfg
        max_age = cfg.metric_max_age or math.ceil(self.task.episode_length / cfg.ppo.num_steps_per_env)
        return MetricWindow(self.task.metric_reduction, cfg.metric_window, max_age)

    @property
    def round(self) -> int:
        return self.rounds.round

    @property
    def candidates(self) -> list[RewardCandidate]:
        return self.arms.candidates

    @property
    def history(self) -> list[dict]:
        return self.log.history

    def _make_bank(self) -> ArmBank:
        obs, cfg = self.env.get_observations(), self.cfg
        if cfg.bank == "batched":
            from orso_warp.batched_bank import BatchedArmBank

            # single mode: one arm holds the batch at a time, so the bank's blocks need no padding; split mode:
            # every arm holds whole blocks of worlds, so the bank's blocks, dividing them, need none either
            return BatchedArmBank(self.K, obs, self.env.num_actions, cfg.ppo, self.device,
                                  precision=cfg.learner_precision, max_active_arms=self.slots_blocks,
                                  slot_group=self.env.num_envs // cfg.num_blocks if cfg.mode == "split" else None,
                                  compile=cfg.learner_compile, compile_mode=cfg.learner_compile_mode)
        return StockArmBank(self.K, obs, self.env.num_actions, cfg.ppo, self.device, precision=cfg.learner_precision)

    def _make_selector(self) -> Selector:
        kwargs = dict(self.cfg.selector_args)
        if self.cfg.selector == "naive" and "steps_per_arm" not in kwargs:
            # Eureka-style: each candidate gets one full training (n_iters) before the next.
            kwargs["steps_per_arm"] = math.ceil(self.cfg.n_iters / self.cfg.steps_per_selection) * self.slots_blocks
        selector = make_selector(self.cfg.selector, self.K, seed=self.cfg.seed + self.round,
                                 metric_range=self.task.metric_range, **kwargs)
        for k in self.arms.unused():
            selector.retire(k)
        return selector

    @property
    def slots_blocks(self) -> int:
        return self.cfg.num_blocks if self.cfg.mode == "split" else 1

    # -- the loop ---------------------------------------------------------------------------------
    def run(self, stop: StopSignals | None = None) -> dict:
        """Train until the budget is spent (then ``finish``) or the time limit. With ``stop`` (the CLI's),
        SIGINT/SIGTERM end the run cleanly too; without, they act as they would anyway."""
        stop = stop or StopSignals(enabled=False)
        stop.at_once = self._stop_at_once
        try:
            return self._run(stop)
        finally:
            if self._lock is not None:
                self._lock.release()

    def _run(self, stop: StopSignals) -> dict:
        from orso_warp.progress import RunProgress

        start, last_step_s = time.monotonic(), 0.0
        limit = self.cfg.stop_after_s
        with stop, RunProgress(self, enabled=self.cfg.progress and distributed.is_rank0()) as progress, \
                logged_failure(self):
            while self.total_env_steps < self.budget_env_steps:
                if distributed.any_rank(stop.signal is not None):  # the step in progress finished and was saved
                    return self.stopped(stop.signal or "SIGTERM")  # (torchrun passes a signal on to every rank)
                if limit is not None and distributed.any_rank(time.monotonic() - start + 1.2 * last_step_s > limit):
                    log.info("stopping before the %g s limit after step %d; resume with --resume %s", limit,
                             self.step_index - 1, self.rd.path)
                    return {"stopped": "time limit", "selection_steps": self.step_index,
                            "env_steps": self.total_env_steps, "budget_env_steps": self.budget_env_steps}
                reason = self.rounds.due(self)
                if reason is not None:
                    self._new_round(reason)
                if self.arms.all_quarantined():
                    log.error("every arm is quarantined; stopping")
                    break
                t0 = time.perf_counter()
                try:
                    row = self.selection_step()
                except sandbox.TamperError as e:  # torch itself could not be restored: nothing can be trusted
                    if distributed.is_distributed():
                        raise  # this process ends; torchrun stops the others (distributed.py)
                    log.error("stopping: %s (the checkpoint of step %d is kept)", e, self.step_index - 1)
                    break
                last_step_s = time.perf_counter() - t0
                self.wall_time += last_step_s
                row["wall_time"] = self.wall_time
                if self.rounds.pending_events:  # generation attempts made right before this step
                    row["generation"] = self.rounds.pending_events
                    self.rounds.pending_events = []
                self.log.step(row)
                self.save()
                progress.update(row)
        return self.finish()

    def kept_steps(self) -> int:
        """Selection steps of the checkpoint on disk: ``saved_steps``, or, when a stop at once lands in a
        save right after its rename, the steps of the new state.pt (told apart by the file's identity)."""
        if self.saving is not None and file_identity(self.rd.state) != self.saving[1]:
            return self.saving[0]
        return self.saved_steps

    def stopped(self, signal_name: str) -> dict:
        """The result of a stop by a signal: the one line that says what is kept and how to go on."""
        kept = self.kept_steps()
        message = f"stopped by {signal_name}: {self.rd.resume_hint(kept)}"
        return {"stopped": signal_name, "message": message, "selection_steps": kept,
                "env_steps": self.total_env_steps, "budget_env_steps": self.budget_env_steps}

    def _stop_at_once(self, signal_name: str) -> str:
        """A second signal, right before the process ends: the folder given back, the line to print. The
        write it cut short leaves only a temporary file (the files it replaces are whole): removed."""
        if distributed.is_rank0():
            for tmp in self.rd.path.rglob("*.tmp"):
                tmp.unlink(missing_ok=True)
        self._release()
        return self.stopped(signal_name)["message"]

    def selection_step(self) -> dict:
        """Allocate slots, run N PPO iterations of every arm that has some, update the selector."""
        cfg, stats = self.cfg, self.arms.stats
        blocks = self._choose_blocks()
        slices = self._allocate(blocks)
        active = [k for k, sl in enumerate(slices) if sl is not None]
        self.unsaved_arms.update(active)
        cs: dict[int, list[float]] = {k: [] for k in active}
        unstable = dict.fromkeys(active, 0)
        losses: dict[int, dict[str, float]] = {}
        components: dict[int, dict[str, float]] = {}

        def record_iteration() -> None:
            """The host's bookkeeping of the last finished iteration: its numbers were copied by
            ``finish_iteration``; read now, while the GPU runs the next rollout if there is one."""
            nonlocal losses
            losses = self.bank.update_stats()
            self.total_env_steps += self.iter_env_steps
            its = self.collector.host_stats()
            for k in active:
                st, it, n_slots = stats[k], its[k], slices[k].stop - slices[k].start
                st.env_steps += self.world_size * n_slots * cfg.ppo.num_steps_per_env
                st.iterations += n_slots / cfg.num_envs
                st.unstable += int(it.unstable)
                unstable[k] += int(it.unstable)
                value = st.window.cs(it)
                cs[k].append(value)
                st.curve.append((self.total_env_steps, value))
                components[k] = self.arms.guards[k].pop_component_means()
                if it.episodes > 0:
                    components[k]["episode_length"] = it.length_sum / it.episodes
                components[k]["unstable_worlds"] = it.unstable
                self.log.iteration(k, st.name, self.total_env_steps, value, losses.get(k, {}), components[k])

        def finish_iteration() -> bool:
            """The update after a rollout, the copies of the iteration's numbers started (one wait, for them),
            the integrity check meanwhile; whether an arm was quarantined (its slots go back next step)."""
            self.bank.start_update()
            self.collector.start_host_stats()
            for k in active:
                self.arms.guards[k].start_read()
            check_integrity(self.arms.guards)  # torch's method tables: a patch is undone, its arm blamed
            return bool(self.arms.quarantine_failures(active))

        # Pipelined so the GPU never waits on the host's bookkeeping: each iteration's numbers are read after
        # the next rollout is launched (its ~100 ms of env steps run meanwhile); the same work, in the same
        # order on the device, and the same decisions (a quarantine stops the step before the next rollout).
        for i in range(cfg.steps_per_selection):
            self.obs = self.collector.rollout(self.bank, self.obs, self.slots.slot_arm)
            if i > 0:
                record_iteration()  # of iteration i - 1
            if finish_iteration():
                break
        record_iteration()

        utilities: dict[int, float] = {}
        for k in active:
            st = stats[k]
            st.pulls += int(blocks[k])
            u = -math.inf if st.quarantined else weighted_step_utility(cs[k], cfg.utility_gamma)
            utilities[k] = u
            if not st.quarantined:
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
            "arm_env_steps": [a.env_steps for a in stats],
            "quarantined": [a.quarantined for a in stats],
            "unstable": [unstable.get(k, 0) for k in range(self.K)],
            "selector": json_safe(self.selector.state()),
            "losses": {str(k): v for k, v in losses.items()},
            "components": {str(k): v for k, v in components.items()},
        }
        self.step_index += 1
        return row

    def _choose_blocks(self) -> np.ndarray:
        """Blocks per arm for the next step, one block at a time (pending blocks count as tentative pulls)."""
        pending = np.zeros(self.K, dtype=np.int64)
        for _ in range(self.slots_blocks):
            pending[self.selector.select(pending if self.cfg.mode == "split" else None)] += 1
        return distributed.same_on_every_rank(pending, "allocation")  # every rank applies it to its worlds

    def _allocate(self, blocks: np.ndarray) -> list[slice | None]:
        """Bind slots, rewards and learners to the arms of this step."""
        slices = self.slots.slices(blocks)
        self.obs = self.slots.apply(slices, self.obs)
        self.env.set_reward_slots([RewardSlot(sl, self.arms.guards[k], self.candidates[k].name)
                                   for k, sl in enumerate(slices) if sl is not None])
        self.bank.set_allocation(slices)
        return slices

    def _new_round(self, reason: str) -> None:
        """A new candidate set replaces every arm by a fresh learner (on failure the current set stays)."""
        cands = self.rounds.new_set(self, reason)
        if cands is not None:
            self.install_set(cands)
        self.save()

    def install_set(self, cands: list[RewardCandidate]) -> None:
        """The current round's set replaces the arms: new guards, fresh learners, selector, stats, slots."""
        self.arms = ArmSet(cands, self.device, self._new_window, self.round, self.cfg.reward_compile)
        for k in range(self.K):
            self.bank.reset_arm(k)
        self.unsaved_arms = set(range(self.K))
        self.selector = self._make_selector()
        self.obs = self.slots.clear()

    @property
    def best_rule(self) -> str:
        """The rule that names the best arm: the final evaluation, or the paper's without one."""
        return "eval" if self.cfg.eval_episodes > 0 else "paper"

    def best_arms(self) -> dict[str, dict | None]:
        """The current set's best arm by each rule (``evaluation.best_arms``)."""
        from orso_warp.evaluation import best_arms

        return best_arms(self)

    # -- checkpoints (run_state.py: what they hold, how they are written and read back) ---------------
    def state_dict(self) -> dict:
        """Everything needed to continue after this step exactly as if never interrupted."""
        return run_state_dict(self)

    def load_state_dict(self, state: dict) -> None:
        load_run_state(self, state)

    def save(self) -> None:
        """state.pt, then the rsl-rl checkpoint of each live arm that learned since its last one."""
        save_run(self)

    def arm_checkpoint(self, k: int) -> dict:
        """Arm k's rsl-rl checkpoint (loadable by rsl-rl's own modules) plus where it stands in the run."""
        st = self.arms.stats[k]
        return self.bank.arm_state_dict(k) | {"iter": st.iterations, "reward_name": st.name, "round": self.round}

    @classmethod
    def resume(cls, run_dir: str | Path, **overrides) -> Orso:
        """Continue a run from its last completed selection step (a kill mid-step loses only that step).
        ``overrides``: config fields to change, applied where safe (``config.RESUME_SAFE``), else refused."""
        rd = RunDir(run_dir)
        distributed.init_from_env()
        cfg, state, lock = read_for_resume(rd, overrides)  # rank 0 holds the folder from here on
        try:
            distributed.require_world_size(state.get("world_size", 1), run_dir)
            # The current candidate set is re-read from its round's folder (round 0: candidates/).
            run = cls(cfg, rd, resuming=True, start_round=state["rounds"]["round"], lock=lock)
        except BaseException:
            if lock is not None:
                lock.release()
            raise
        try:
            run.load_state_dict(state)
        except (RuntimeError, KeyError, ValueError) as e:  # e.g. a tensor of another size than this run's
            run._release()
            raise does_not_fit(rd, e) from e
        return run

    # -- the end ------------------------------------------------------------------------------------
    def finish(self) -> dict:
        """The run's summary (summary.json): the best candidate by the run's rule, every arm's standing."""
        return finish_run(self)

    def close(self) -> None:
        self.log.close()
        self._release()
        shutil.rmtree(self.rd.path / "validation" / "tmp", ignore_errors=True)

    def _release(self) -> None:
        """Give the run folder back: its lock and run.log's handler."""
        if self._lock is not None:
            self._lock.release()
        if self._log_handler is not None:
            logging.getLogger("orso_warp").removeHandler(self._log_handler)
            self._log_handler.close()
            self._log_handler = None


__all__ = ["Orso", "OrsoConfig", "human_normalised"]
