"""Roll out an arm's policy (deterministic actions) and write one MCAP file per episode.

Poses are buffered on the device during the rollout, (T, worlds, nbody, 3/4), and leave it once
at the end; each world plays one episode. Files: RUN_DIR/episodes/arm<k>_<name>_ep<i>.mcap
(``round<r>_arm<k>_<name>_ep<i>.mcap`` for an arm of candidate set r > 0).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import torch

from orso_warp import checkpoint, rounds
from orso_warp.arms import PPOConfig, StockArmBank
from orso_warp.candidates import GuardedReward, RewardCandidate, candidate_from_code
from orso_warp.env import EnvConfig, OrsoEnv, RewardSlot
from orso_warp.mcap_log import write_episode, write_layout
from orso_warp.run_dir import RunDir
from orso_warp.task import Task, get_task
from orso_warp.task_copy import run_config

log = logging.getLogger(__name__)


def rollout_and_write(
    task: Task,
    policy,
    candidate: RewardCandidate,
    episodes: int,
    out_dir: Path,
    prefix: str,
    metadata: dict[str, str],
    device: str | None = None,
    seed: int = 0,
    overwrite: bool = True,
) -> list[Path]:
    """``policy(obs TensorDict) -> actions``; one world per episode, each recorded until it first ends.

    The reward runs under its guard, as in training: a reward that fails here is zero from then on and
    the failure is logged and written into the episodes' metadata; the recording goes on. Without
    ``overwrite``, episode files that exist already are an error (checked before anything runs)."""
    paths = [out_dir / f"{prefix}_ep{i}.mcap" for i in range(episodes)]
    existing = [p for p in paths if p.exists()]
    if existing and not overwrite:
        more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
        raise FileExistsError(f"{existing[0]}{more} exist already: pass --overwrite to replace them")
    env = OrsoEnv(task, EnvConfig(num_envs=episodes, device=device, seed=seed, use_cuda_graph=False))
    guard = GuardedReward(candidate, env.device)
    env.set_reward_slots([RewardSlot(slice(0, episodes), guard, candidate.name)])
    T, n, nb = task.episode_length, episodes, env.mjm.nbody
    dev = env.device
    # Device-side buffers for the whole rollout: one transfer at the end.
    xpos = torch.zeros(T, n, nb, 3, device=dev)
    xquat = torch.zeros(T, n, nb, 4, device=dev)
    actions = torch.zeros(T, n, env.num_actions, device=dev)
    reward = torch.zeros(T, n, device=dev)
    metric = torch.zeros(T, n, device=dev)
    terminated = torch.zeros(T, n, dtype=torch.bool, device=dev)
    time_out = torch.zeros(T, n, dtype=torch.bool, device=dev)
    comp_bufs: dict[str, torch.Tensor] = {}
    length = torch.full((n,), T, dtype=torch.long, device=dev)
    alive = torch.ones(n, dtype=torch.bool, device=dev)

    obs = env.reset_all()
    with torch.inference_mode():
        for t in range(T):
            # Frame t is the state the policy sees before action t; channels at t describe that step.
            env.sim.forward_kinematics()
            xpos[t], xquat[t] = env.sim.xpos, env.sim.xquat
            a = policy(obs)
            actions[t] = a.clamp(-1, 1)
            obs, rew, dones, extras = env.step(a)
            reward[t] = rew
            metric[t] = env.reward_state["task_metric"]
            terminated[t] = extras["terminated"]
            time_out[t] = extras["time_outs"]
            for k, v in guard.last_components.items():
                comp_bufs.setdefault(k, torch.zeros(T, n, device=dev))[t] = v
            length = torch.where(dones & alive, t + 1, length)
            alive &= ~dones
            if t % 50 == 49 and not bool(alive.any()):  # one host check every 50 steps
                break

    failure = guard.failure()
    if failure is not None:
        log.warning("recording %s: reward %s failed, its reward is 0 from then on: %s", prefix, candidate.name, failure)
        metadata = metadata | {"reward_failure": failure}
    host = {k: v.cpu().numpy() for k, v in
            dict(xpos=xpos, xquat=xquat, actions=actions, reward=reward, metric=metric,
                 terminated=terminated, time_out=time_out).items()}
    comps_host = {k: v.cpu().numpy() for k, v in comp_bufs.items()}
    lengths = length.cpu().tolist()
    out_dir.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        L = lengths[i]
        times = env.dt * torch.arange(L, dtype=torch.float64).numpy()
        channels = {
            "/action": {"action": host["actions"][:L, i]},
            "/reward": {"total": host["reward"][:L, i], **{k: v[:L, i] for k, v in comps_host.items()}},
            "/task_metric": {"value": host["metric"][:L, i]},
            "/events": {"terminated": host["terminated"][:L, i].astype(float),
                        "time_out": host["time_out"][:L, i].astype(float)},
        }
        write_episode(paths[i], env.mjm, times, host["xpos"][:L, i], host["xquat"][:L, i], channels,
                      metadata | {"episode": str(i), "length": str(L)})
    write_layout(out_dir / "foxglove_layout.json", follow_frame=_root_body(env), reward_components=["total"])
    return paths


def _root_body(env: OrsoEnv) -> str:
    import mujoco

    name = mujoco.mj_id2name(env.mjm, mujoco.mjtObj.mjOBJ_BODY, 1)
    return name or "body1"


def record_arm(run, arm: int, episodes: int) -> list[Path]:
    """Called at the end of ``train``: record the best arm of a live run."""
    bank = run.bank
    cand = run.candidates[arm]
    r = getattr(run, "round", 0)
    meta = _episode_meta(run.task.name, arm, r, cand, json.dumps(run.cfg.to_dict(), default=str))
    return rollout_and_write(run.task, lambda obs: bank.act_inference(obs, arm), cand, episodes,
                             run.rd.episodes, _prefix(arm, cand.name, r), meta, device=run.cfg.device,
                             seed=run.cfg.seed + 1)


def _episode_meta(task_name: str, arm: int, round_index: int, cand, config_json: str) -> dict[str, str]:
    """MCAP file metadata of a recorded episode."""
    return {"task": task_name, "arm": str(arm), "round": str(round_index), "candidate": cand.name,
            "reward_code": cand.code, "config": config_json}


def _policy_from_checkpoint(task: Task, cfg: dict, ckpt_path: Path, device: str | None):
    """A deterministic policy rebuilt from an arm's rsl-rl checkpoint (a one-arm stock bank)."""
    ppo = cfg.get("ppo", {})
    ppo_cfg = PPOConfig(**{**ppo, "hidden_dims": tuple(ppo.get("hidden_dims", PPOConfig().hidden_dims))})
    probe = OrsoEnv(task, EnvConfig(num_envs=1, device=device, use_cuda_graph=False))
    bank = StockArmBank(1, probe.get_observations(), probe.num_actions, ppo_cfg, probe.device)
    bank.load_arm_state_dict(0, checkpoint.load(ckpt_path, map_location=probe.device, remedy=ARM_REMEDY))
    return lambda obs: bank.act_inference(obs, 0)


def _prefix(arm: int, name: str, round_index: int) -> str:
    return f"arm{arm}_{name}" if round_index == 0 else f"round{round_index}_arm{arm}_{name}"


def record_checkpoint(rd: RunDir, best: dict, episodes: int, device: str | None = None, seed: int = 0) -> list[Path]:
    """Record the best-so-far of an earlier round from its copy under RUN_DIR/best/ (end of ``train``)."""
    cand = candidate_from_code(best["code"], best["name"])
    return _record_from_checkpoint(rd, best["arm"], best["round"], cand, rd.path / best["checkpoint"], episodes,
                                   device, seed)


def _record_from_checkpoint(rd: RunDir, arm: int, round_index: int, cand, ckpt_path: Path, episodes: int,
                            device: str | None, seed: int, overwrite: bool = True) -> list[Path]:
    """Rebuild an arm's policy from its checkpoint and write its episodes (the run's config gives task and PPO)."""
    cfg = rd.read_config()
    task = get_task(run_config(rd.path, cfg)["task"])  # the run's copy of a task file
    policy = _policy_from_checkpoint(task, cfg, ckpt_path, device)
    meta = _episode_meta(task.name, arm, round_index, cand, json.dumps(cfg))
    return rollout_and_write(task, policy, cand, episodes, rd.episodes, _prefix(arm, cand.name, round_index), meta,
                             device=device, seed=seed, overwrite=overwrite)


ARM_REMEDY = "restore it, or record/export another arm"


def _current_round(rd: RunDir) -> int:
    """The run's current candidate set: state.pt's, or with state.pt damaged the last set's folder
    (an arm's own checkpoint does not need state.pt)."""
    try:
        return int(checkpoint.load(rd.state)["rounds"]["round"])
    except checkpoint.CheckpointError as e:
        r = 0
        while (rounds.candidates_dir(rd, r + 1) / "validation.json").is_file():
            r += 1
        log.warning("%s; taking the last candidate set's folder (round %d)", e, r)
        return r


@dataclass
class ArmChoice:
    """One trained arm of a run folder: where its checkpoint and reward code are."""

    arm: int
    round: int
    name: str
    checkpoint: Path
    code: str

    @property
    def tag(self) -> str:
        """File stem of its exports (and of its recorded episodes)."""
        return f"arm{self.arm}_{self.name}" if self.round == 0 else f"round{self.round}_arm{self.arm}_{self.name}"


def resolve_arm(rd: RunDir, arm: str | int = "best", round_index: int | None = None) -> ArmChoice:
    """The arm ``record`` would replay: ``"best"`` is summary.json's best over every candidate set (its
    copy under ``best/`` when the run kept one); an index is an arm of set ``round_index`` (default: the last)."""
    if not rd.exists():
        raise FileNotFoundError(f"{rd.path} is not a run folder ({rd.started.name} missing)")
    summary = rd.read_json(rd.summary) if rd.summary.is_file() else None
    best_ck = None
    if arm == "best":
        if summary is None:
            raise FileNotFoundError(f"{rd.summary} missing: the run has not finished; pass --arm ID")
        if summary.get("best_arm") is None:
            raise ValueError(f"{rd.path} has no best arm ({summary.get('no_best', 'none was reported')}); pass --arm ID")
        arm_id, round_index = int(summary["best_arm"]), int(summary.get("best_round", 0))
        best_ck = summary.get("best_checkpoint")
    else:
        arm_id = int(arm)
        if round_index is None and summary is not None:
            round_index = int(summary.get("round", 0))
        elif round_index is None:
            round_index = _current_round(rd)
    folder = rounds.candidates_dir(rd, round_index)
    if not (folder / "validation.json").is_file():
        raise FileNotFoundError(f"no candidate set for round {round_index}: {folder / 'validation.json'}")
    names = json.loads((folder / "validation.json").read_text())["valid"]
    if not 0 <= arm_id < len(names):
        raise ValueError(f"arm {arm_id} out of range: round {round_index} has {len(names)} arms (0..{len(names) - 1})")
    name = names[arm_id]
    ckpt = rd.path / best_ck if best_ck and (rd.path / best_ck).is_file() else \
        rounds.arm_checkpoint(rd, arm_id, name, round_index)
    if not ckpt.is_file():
        raise FileNotFoundError(f"no checkpoint for arm {arm_id} ({name}): {ckpt}")
    return ArmChoice(arm_id, round_index, name, ckpt, (folder / f"{name}.py").read_text())


def record_run_dir(run_dir: str | Path, arm: str | int = "best", episodes: int = 1,
                   device: str | None = None, round_index: int | None = None, overwrite: bool = False) -> list[Path]:
    """``orso-warp record RUN_DIR``: rebuild an arm's policy from its rsl-rl checkpoint and record it.

    ``arm="best"``: the run's overall best (``summary.json``; its copy under ``best/`` when the run has
    one). An arm index refers to candidate set ``round_index`` (default: the run's last one). Episode
    files already there (the end of ``train`` records the best arm's) are replaced only with ``overwrite``.
    """
    rd = RunDir(run_dir)
    lock = rd.claim("record", new=False)
    try:
        choice = resolve_arm(rd, arm, round_index)
        cand = candidate_from_code(choice.code, choice.name)
        return _record_from_checkpoint(rd, choice.arm, choice.round, cand, choice.checkpoint, episodes, device, seed=0,
                                       overwrite=overwrite)
    finally:
        lock.release()
