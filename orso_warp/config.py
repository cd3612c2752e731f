"""Every knob of an ORSO run, with the paper's defaults (budget B x n_iters, N = n_iters // 100).

``OrsoConfig`` is what ``orso-warp train`` parses its flags from (tyro) and what a run folder's
``config.json`` holds; ``--resume`` rebuilds the run from it. Its parts (``PPOConfig``, ``LLMConfig``)
and ``CurvesConfig`` are defined here too, with no import of torch, so that the CLI parses its flags
and prints its help without loading the training stack.
"""

from __future__ import annotations

import copy
import math
import os
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, Literal


def env_world_size() -> int:
    """World size torchrun announces (1 without torchrun). Here, free of torch, so that the CLI's error
    line and the config check read it without loading the training stack."""
    return int(os.environ.get("WORLD_SIZE", "1"))


@dataclass
class PPOConfig:
    """rsl-rl 6.x PPO hyper-parameters shared by every arm (one full training = ``n_iters``)."""

    num_steps_per_env: int = 24
    """Rollout length per PPO iteration."""
    hidden_dims: tuple[int, ...] = (256, 128, 128)
    """Actor and critic MLP hidden sizes."""
    activation: str = "elu"
    init_noise_std: float = 1.0
    obs_normalization: bool = True
    """Per-arm empirical observation normaliser (rsl-rl's EmpiricalNormalization)."""
    learning_rate: float = 1e-3
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.0
    max_grad_norm: float = 1.0
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    reward_scale: float = 1.0
    """Every arm's reward is multiplied by this before PPO sees it (rl_games' ``reward_shaper.scale_value``,
    0.01 in Isaac Gym's hand and cabinet tasks). rsl-rl clips each update's value change at ``clip_param``
    in reward units, so a critic cannot follow returns in the hundreds; the candidates, their logged
    components and the task metric stay in their own units."""

    def rsl_rl_cfg(self) -> dict:
        """The rsl-rl 6.x train config dict this dataclass stands for."""
        model = {
            "class_name": "MLPModel",
            "hidden_dims": list(self.hidden_dims),
            "activation": self.activation,
            "obs_normalization": self.obs_normalization,
        }
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
            "multi_gpu": None,
            "algorithm": {
                "class_name": "PPO",
                "learning_rate": self.learning_rate,
                "num_learning_epochs": self.num_learning_epochs,
                "num_mini_batches": self.num_mini_batches,
                "clip_param": self.clip_param,
                "gamma": self.gamma,
                "lam": self.lam,
                "value_loss_coef": self.value_loss_coef,
                "entropy_coef": self.entropy_coef,
                "max_grad_norm": self.max_grad_norm,
                "schedule": self.schedule,
                "desired_kl": self.desired_kl,
            },
            "actor": {
                **model,
                "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": self.init_noise_std},
            },
            "critic": copy.deepcopy(model),
        }

    def to_dict(self) -> dict:
        return asdict(self)



@dataclass
class LLMConfig:
    """Where and how to ask for reward samples."""

    base_url: str = "https://api.openai.com/v1"
    """OpenAI-compatible API root; ``/chat/completions`` is appended (vLLM, Ollama, llama.cpp serve it too)."""
    model: str = "gpt-4o"
    """Model name sent to the server."""
    api_key_env: str = "OPENAI_API_KEY"
    """Environment variable holding the API key; may be unset only for a loopback base_url (local servers)."""
    temperature: float = 1.0
    """Sampling temperature (high: diverse candidates, as in Eureka)."""
    timeout_s: float = 60.0
    """Per-request socket timeout."""
    max_retries: int = 3
    """Retries of one request after HTTP 429/5xx, timeouts and connection errors (then LLMError)."""
    backoff_s: float = 2.0
    """First retry delay; doubles on each retry (a server's Retry-After wins when it is longer)."""
    samples_per_call: int = 8
    """Replies per attempt, requested with ``n``."""
    max_attempts: int = 10
    """Attempts (of ``samples_per_call`` samples each) before giving up on reaching k valid samples."""
    max_tokens: int | None = None
    """Reply length cap sent to the server; None leaves it to the server."""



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
    selector_args: dict[str, float | str] = field(default_factory=dict)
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
    n_iters: int | None = None
    """PPO iterations of one full training of one policy. None: the task's own (``Task.n_iters``)."""
    iters_per_step: int | None = None
    """N, PPO iterations per selection step. Default max(1, n_iters // 100)."""
    utility_gamma: float = 0.9
    """g in wacs = sum_j cs_j g^(L-1-j) / sum_j g^(L-1-j): recent iterations of a step weigh more."""
    metric_window: int = 32
    """Episode-total metrics (cartpole): cs_j = mean metric of an arm's most recent finished episodes,
    at least this many (whole iterations). Per-step metrics (speed) use every step instead (utility.py)."""
    metric_max_age: int | None = None
    """Episode-total metrics: the oldest finished episodes cs_j may use, in the arm's own PPO iterations.
    None: one longest episode, ceil(episode_length / ppo.num_steps_per_env)."""
    bank: Literal["stock", "batched"] = "batched"
    """batched: the K learners as one stacked computation, CUDA-graphed (batched_bank.py; equal to stock
    rsl-rl in the parity tests). stock: one unmodified rsl-rl PPO per arm (the reference)."""
    learner_precision: Literal["auto", "fp32", "tf32", "bf16"] = "auto"
    """The learners' arithmetic (policy inference, PPO update); the physics and the rewards are never affected.
    fp32: full precision, as rsl-rl runs by default (the reference). tf32 (CUDA): TensorFloat-32 tensor cores
    (10-bit mantissa products, fp32 sums). bf16 (batched bank only, every device): the MLPs' hidden layers in
    bfloat16 (their matmuls' inputs and weights; each product gets its fp32 bias and its activation in fp32),
    their output layers (the actor's mean, the value), the losses, the parameters and Adam in fp32 (TF32
    matmuls on CUDA). auto: bf16 where the batched bank runs on CUDA, tf32 for the stock bank on CUDA, fp32 on
    the CPU (where tf32 is fp32 and bf16 matmuls are slow). Why bf16 is the default on CUDA: the humanoid's one
    learner 0.86 of the env loop alone with it on an H100 and an H200, 0.83 in TF32 (H100; 4096 worlds,
    2026-12-22), and the ant's learning curves with it, three seeds, within the spread of three TF32 seeds'
    (docs/benchmarks.md)."""
    learner_compile: bool | None = None
    """torch.compile the batched bank's policy step, PPO minibatch loss and optimizer step (``compiled.py``):
    their hundreds of small kernels fused into a few (the one-learner humanoid loop: 0.82 of the env loop
    alone against 0.74 eager, H200, 2026-12-21). Falls back to eager (logged) where compilation fails; costs
    a compilation at start-up (~1 min). Batched bank only. None (the default): on where the batched bank runs
    on CUDA, off on the CPU (where compiling costs more than it saves). Its CUDA tests pass and the ant's
    curves with it, three seeds, follow the eager ones' within their spread (docs/benchmarks.md)."""
    learner_compile_mode: Literal["default", "max-autotune"] = "default"
    """With ``learner_compile``: "max-autotune" lets Inductor time its own Triton matmul kernels against
    cuBLAS for each shape and fuse the activations into them (a longer compilation at start-up)."""
    fused_rollout: bool = False
    """Capture the batched bank's rollout work into the env step's CUDA graphs (``collector.py``): a rollout
    step is three graph launches instead of five plus ~20 kernels from Python. The same computation in the
    same order (equal to the unfused rollout on the CPU; to rounding drift on CUDA). Batched bank only. Off
    by default: on an H100 (2026-12-21) the whole loop was no faster with it (docs/benchmarks.md)."""
    reward_compile: bool | None = None
    """Run each candidate's reward, with the guard's checks of its output, as one graph compiled by
    TorchInductor (``candidates.GuardedReward``): a few fused kernels per env step where the eager call is one
    kernel per torch op (humanoid's human reward: ~45 with the guard's), the cost that grows with K in split
    mode. The reward's Python runs once, traced on fake tensors under the same limits (``sandbox.trace_reward``);
    at each block size the graph is used only after it gave the eager call's numbers (to float rounding). A
    reward that cannot be traced runs eagerly (logged). Costs a compilation per candidate at start-up. On an
    H200 (2026-12-22, humanoid, 4096 worlds) the env with 8 / 16 rewards went from 0.90 / 0.81 to 0.97 / 0.94
    of the env with one, split K = 8 / 16 from 0.72 / 0.66 to 0.77 / 0.75 of the env loop (docs/benchmarks.md);
    its CUDA tests (tests/test_reward_compile.py) pass on an H100 and an H200. None (the default): on CUDA,
    off on the CPU (where the compilation, a C++ compiler's, costs more than it saves)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    seed: int = 0
    run_dir: str | None = None
    """Run folder. Default runs/<task>-<selector>-<mode>-<time>."""
    validation_envs: int = 16
    validation_steps: int = 50
    record_episodes: int = 1
    """Episodes of the best arm recorded to MCAP when the run ends (0: none)."""
    eval_episodes: int = 16
    """Final evaluation (the default best-arm rule): episodes per live arm of its latest policy, played
    deterministically at the end (and before a new candidate set replaces the arms). 0: no evaluation;
    the best arm is then the paper's (highest single-step utility)."""
    human_run: str | None = None
    """Run folder of a --baseline human run: gives the human-normalised score in the summary."""
    sparse_run: str | None = None
    """Run folder of a --baseline metric run (the 'sparse' score of the normalisation)."""
    progress: bool = True
    stop_after_s: float | None = None
    """Stop cleanly, checkpoint kept, before a selection step that would end after this many seconds of
    this process's training (GPU jobs with a wall-clock limit); ``--resume`` continues. None: no limit."""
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
        if self.n_iters is not None and self.n_iters < 1:
            bad(f"n_iters must be >= 1, got {self.n_iters}")
        if self.iters_per_step is not None and self.iters_per_step < 1:
            bad(f"iters_per_step must be >= 1, got {self.iters_per_step}")
        if self.mode not in ("single", "split"):
            bad(f"mode must be 'single' or 'split', got {self.mode!r}")
        if self.mode == "split" and (self.num_blocks < 1 or self.num_envs % self.num_blocks):
            bad(f"num_envs ({self.num_envs}) must be a multiple of num_blocks ({self.num_blocks})")
        if self.eval_episodes < 0:
            bad(f"eval_episodes must be >= 0, got {self.eval_episodes}")
        if self.metric_window < 1:
            bad(f"metric_window must be >= 1, got {self.metric_window}")
        if self.metric_max_age is not None and self.metric_max_age < 1:
            bad(f"metric_max_age must be >= 1 (or None), got {self.metric_max_age}")
        if not 0.0 <= self.utility_gamma <= 1.0:
            bad(f"utility_gamma must be in [0, 1], got {self.utility_gamma}")
        if self.bank not in ("stock", "batched"):
            bad(f"bank must be 'stock' or 'batched', got {self.bank!r}")
        if self.learner_precision not in ("auto", "fp32", "tf32", "bf16"):
            bad(f"learner_precision must be 'auto', 'fp32', 'tf32' or 'bf16', got {self.learner_precision!r}")
        if self.learner_precision == "bf16" and self.bank != "batched":
            bad("learner_precision='bf16' runs the batched bank's hidden layers in bfloat16: it needs bank='batched'")
        if self.learner_compile and self.bank != "batched":
            bad("learner_compile compiles the batched bank's functions: it needs bank='batched'")
        if self.learner_compile_mode not in ("default", "max-autotune"):
            bad(f"learner_compile_mode must be 'default' or 'max-autotune', got {self.learner_compile_mode!r}")
        if self.fused_rollout and self.bank != "batched":
            bad("fused_rollout fuses the batched bank's rollout into the env step: it needs bank='batched'")
        if self.ppo.num_steps_per_env < 1 or self.ppo.num_mini_batches < 1:
            bad("ppo.num_steps_per_env and ppo.num_mini_batches must be >= 1")
        if not (self.ppo.reward_scale > 0 and math.isfinite(self.ppo.reward_scale)):
            bad(f"ppo.reward_scale must be a positive number, got {self.ppo.reward_scale}")
        if self.generator not in ("none", "parametric", "llm"):
            bad(f"generator must be 'none', 'parametric' or 'llm', got {self.generator!r}")
        if self.stop_after_s is not None and not self.stop_after_s > 0:
            bad(f"stop_after_s must be > 0 (or None), got {self.stop_after_s}")
        if self.rounds < 1:
            bad(f"rounds must be >= 1, got {self.rounds}")
        if self.rounds > 1 and self.generator == "none":
            bad("rounds > 1 needs --generator parametric or llm (new candidate sets must come from somewhere)")
        if self.generator != "none" and env_world_size() > 1:
            bad(f"--generator {self.generator} (new candidate sets within a run) is not supported under torchrun yet")
        if self.generator != "none" and self.baseline != "none":
            bad(f"--generator {self.generator} makes new candidate sets; it cannot run with --baseline {self.baseline}")

    def for_device(self, device: str) -> OrsoConfig:
        """This config with the settings left to the device (``learner_precision="auto"``, ``learner_compile``
        and ``reward_compile`` None) decided for the run's ``device`` ("cpu", "cuda:N"), so the run's folder
        records what ran."""
        cuda, batched = device.startswith("cuda"), self.bank == "batched"
        precision = self.learner_precision
        if precision == "auto":
            precision = ("bf16" if batched else "tf32") if cuda else "fp32"
        return replace(self, learner_precision=precision,
                       learner_compile=cuda and batched if self.learner_compile is None else self.learner_compile,
                       reward_compile=cuda if self.reward_compile is None else self.reward_compile)

    def for_task(self, task) -> OrsoConfig:
        """This config with the task's training defaults filled in: ``n_iters`` when None, and each PPO
        setting the task overrides (``Task.ppo``) that is still at PPOConfig's default."""
        defaults = PPOConfig()
        ppo = {k: v for k, v in task.ppo.items() if getattr(self.ppo, k) == getattr(defaults, k)}
        return replace(self, n_iters=self.n_iters or task.n_iters, ppo=replace(self.ppo, **ppo))

    @property
    def steps_per_selection(self) -> int:
        return self.iters_per_step or max(1, self.n_iters // 100)

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict, source: str | Path = "config") -> OrsoConfig:
        """The inverse of ``to_dict``; a key that is no field (of ``source``) is an error naming it."""
        d = dict(d)
        ppo, llm = dict(d.pop("ppo", {})), dict(d.pop("llm", {}))
        for prefix, cls, keys in (("", OrsoConfig, d), ("ppo.", PPOConfig, ppo), ("llm.", LLMConfig, llm)):
            unknown = sorted(set(keys) - {f.name for f in fields(cls)})
            if unknown:
                raise ValueError(f"{source}: unknown field {prefix}{unknown[0]} (not in this orso-warp's "
                                 f"{cls.__name__}; written by another version, or edited): remove it")
        if "hidden_dims" in ppo:
            ppo["hidden_dims"] = tuple(ppo["hidden_dims"])
        return OrsoConfig(**d, ppo=PPOConfig(**ppo), llm=LLMConfig(**llm))


@dataclass
class CurvesConfig:
    """One curve measurement: every candidate of a set, trained to n_iters on num_envs worlds each."""

    task: str = "cartpole"
    candidates: str | None = None
    """Candidate folder (default: the task's shipped set). The human reward and the task metric alone
    ("no design", the sparse baseline) are added when the folder lacks them."""
    num_envs: int = 4096
    """Worlds per candidate (the batch holds K x num_envs)."""
    n_iters: int | None = None
    """PPO iterations of each candidate's training (None: the task's default)."""
    seed: int = 0
    device: str | None = None
    run_dir: str | None = None
    """The measurement's run folder (default runs/curves-<task>-<set>-s<seed>, with group_size
    -<the group's first candidate>); ``--resume`` it to continue (with group_size, running the same
    command again continues the group's unfinished run)."""
    out: str | None = None
    """The result JSON (default experiments/results/curves/<task>_<set>_s<seed>.json)."""
    stop_after_s: float | None = None
    """Stop cleanly before this many seconds (resume later); None: run to the end."""
    group_size: int | None = None
    """Measure at most this many of the set's candidates in this run: the first ones (in name order, the
    references first) that the result file lacks; their curves are added to it. Each group is a whole
    measurement of its own, so a set too long for one GPU job is measured a group per job, and each job
    continues from the committed file (a lost machine loses at most one group). None: the whole set."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    progress: bool = True


RESUME_SAFE = frozenset({"budget", "n_iters", "progress", "stop_after_s", "record_episodes", "eval_episodes",
                         "human_run", "sparse_run", "llm"})
"""Fields a resumed run may change: how long it goes on and what it reports, never what its checkpoint
holds (sizes, seeds, the selector, the candidates). Every other change is refused by name."""


def config_diff(a: Any, b: Any, prefix: str = "") -> dict[str, tuple[Any, Any]]:
    """The fields of two configs that differ, dotted (``ppo.hidden_dims``), with both values."""
    if not (is_dataclass(a) and is_dataclass(b)):
        return {} if a == b else {prefix.rstrip("."): (a, b)}
    out: dict[str, tuple[Any, Any]] = {}
    for f in fields(a):
        out |= config_diff(getattr(a, f.name), getattr(b, f.name), f"{prefix}{f.name}.")
    return out


def unsafe_changes(old: OrsoConfig, new: OrsoConfig) -> dict[str, tuple[Any, Any]]:
    """The changes from ``old`` to ``new`` a resume cannot honour: outside ``RESUME_SAFE``, or a new
    ``n_iters`` that would change the step size or the naive selector's turns."""
    diff = {k: v for k, v in config_diff(old, new).items() if k.split(".")[0] not in RESUME_SAFE}
    if old.n_iters != new.n_iters and (old.steps_per_selection != new.steps_per_selection or old.selector == "naive"):
        diff["n_iters"] = (old.n_iters, new.n_iters)
    return diff


def resumed_config(stored: OrsoConfig, overrides: dict[str, Any]) -> OrsoConfig:
    """``stored`` with the flags given to ``--resume`` applied, or a ValueError naming each one refused."""
    new = replace(stored, **overrides)
    refused = unsafe_changes(stored, new)
    if refused:
        named = ", ".join(f"{k} (run: {a!r}, given: {b!r})" for k, (a, b) in refused.items())
        raise ValueError(f"--resume cannot change {named}: a run keeps these from its start; start a new run "
                         f"(another --run-dir) to change them. It may change: {', '.join(sorted(RESUME_SAFE))}")
    return new


__all__ = ["RESUME_SAFE", "CurvesConfig", "LLMConfig", "OrsoConfig", "PPOConfig", "config_diff", "env_world_size",
           "resumed_config", "unsafe_changes"]
