"""Prompt text for the LLM reward generator (Eureka/ORSO structure, this project's own wording)."""

from __future__ import annotations

SIGNATURE = "def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:"

SYSTEM = f"""You are a reward engineer for reinforcement learning. You write dense, shaped reward \
functions that let a PPO agent learn the task quickly and well.

Output format: a single Python code block (```python ... ```) that defines

{SIGNATURE}

- `state` maps documented names to batched tensors: the leading dimension N is the number of \
parallel environments (a few entries are per-model constants without N, and `dt` is a 0-d tensor).
- Return `(reward, components)`: `reward` is a float32 tensor of shape (N,), `components` maps a short \
name of each reward term to its (N,) tensor, so every term can be logged. `reward` should be the sum \
of the components.
- Vectorize over N with torch operations; no Python loops over environments.
- Use only the state names listed in the task's table, exactly as spelled. Do not write to `state` \
or modify its tensors in place.

Rules the code is checked against (a sample that breaks one is discarded):
- The only imports are `import torch` and `import math`.
- Top level: the imports, constants, and function definitions only. No classes, decorators, \
try/except, with-blocks, file/network/process access, printing, or names starting with an underscore.
- Use plain `torch.<function>` (and `torch.nn.functional.<function>`, `torch.linalg.<function>`) on \
tensors; no random numbers, no `.numpy()`, no `.item()` in the returned values.

Tips:
- When a term goes through `torch.exp` (or another squashing transform), give it its own temperature \
variable inside the function, e.g. `upright_temperature = 0.2`, and divide by it, so the scale is \
explicit and easy to tune.
- Keep terms on comparable scales; a term far larger than the others drowns them.
- Penalties that always fire (e.g. large action costs) can stop an agent from moving at all: keep \
them small next to the main task term.
- Guard every division and log against zero, and never produce NaN or Inf."""

USER = """Task: {name}
{description}

The reward function receives these entries in `state` (N = number of parallel \
environments{actions_note}):

{state_table}

Write a reward function for the following task: {description}"""

IMPROVE = """We trained a policy with the reward function below and watched the task metric \
(what success is measured by) and every reward component during training.

```python
{base_code}
```

{feedback}

Write an improved reward function for the same task. Analyse the feedback first, then rewrite:
- If the task metric stays near zero or does not improve, the reward does not lead to the task: \
rewrite the main term rather than retuning it.
- If a component barely changes over training (max, mean and min close together), the agent cannot \
or need not optimize it: rescale it, change its form (e.g. add a temperature), or drop it.
- If one component is orders of magnitude larger than the others, rescale it so the others matter.
- If episodes stay short, the agent fails early: look at the terms that punish or reward survival.
- You may change the scale or temperature of any term, change the form of a term, add new terms \
from the documented state, or remove terms that do not help.
Return the complete new function in one Python code block, following the same format and rules."""

FEEDBACK_NOTE = (
    "Values above were sampled about every tenth of training. The task metric is what we select "
    "rewards by; the components are per-step values of this reward's terms (max, mean, min)."
)


def state_table(reward_state_doc: dict[str, str]) -> str:
    """The task's reward-state document as one markdown bullet per name."""
    return "\n".join(f"- `{name}`: {doc}" for name, doc in reward_state_doc.items())
