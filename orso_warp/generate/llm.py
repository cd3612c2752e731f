"""LLM reward generator (Eureka/ORSO style) over any OpenAI-compatible chat-completions endpoint.

Plain HTTP through urllib, no SDK: ``POST {base_url}/chat/completions`` with ``model``, ``messages``,
``temperature`` and ``n`` (samples per call); the replies are ``choices[i].message.content``. Servers
that ignore ``n`` and return fewer choices are asked again for the rest.

Rejection sampling: up to ``max_attempts`` calls until ``k`` samples pass the injected ``validate``
(``orso_warp.sandbox.validate_rewards`` on recorded states, in the lead's wiring). Everything is
logged under ``log_dir`` as it happens: ``log.jsonl`` (requests with their full prompts, raw replies,
rejections, validation results, errors) and ``candidates/<name>.py`` for every extracted sample.
"""

from __future__ import annotations

import ipaddress
import json
import math
import os
import re
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import urlparse

from orso_warp.config import LLMConfig  # noqa: F401  (defined beside OrsoConfig; imported from here too)
from orso_warp.generate import Candidate, Validate, prompts

if TYPE_CHECKING:
    from orso_warp.sandbox import ValidationResult


class LLMError(RuntimeError):
    """The endpoint could not be used: bad key, HTTP error, repeated timeouts, malformed reply."""


@dataclass
class Rejection:
    """A sample that did not become a candidate."""

    name: str
    reason: str
    """"no code block", "unsafe: ...", "raised ...", "reward has NaN ..." (see orso_warp.sandbox)."""
    code: str | None = None


@dataclass
class GenerationResult:
    """Outcome of one ``LLMGenerator.generate`` call."""

    candidates: list[Candidate]
    """Samples that passed validation, at most k."""
    rejected: list[Rejection]
    validation: dict[str, ValidationResult] = field(default_factory=dict)
    """Validation result of every sample that had code."""
    surplus: list[Candidate] = field(default_factory=list)
    """Valid samples beyond the first k (the last attempt may overshoot)."""
    attempts: int = 0


def is_loopback(url: str) -> bool:
    """True for http(s)://localhost, 127.x.x.x or [::1]: a local server that needs no API key."""
    host = urlparse(url).hostname or ""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ChatClient:
    """Minimal chat-completions client with retries."""

    def __init__(self, cfg: LLMConfig, log: Callable[[dict[str, object]], None] | None = None) -> None:
        self.cfg = cfg
        if urlparse(cfg.base_url).scheme not in ("http", "https"):  # urllib would also open file: URLs
            raise LLMError(f"base_url must be http(s)://..., got {cfg.base_url!r}")
        self.url = cfg.base_url.rstrip("/") + "/chat/completions"
        self.key = os.environ.get(cfg.api_key_env, "")
        self.log = log or (lambda record: None)
        if not self.key and not is_loopback(cfg.base_url):
            raise LLMError(
                f"environment variable {cfg.api_key_env} is not set; it must hold the API key for "
                f"{cfg.base_url} (only a loopback base_url may run without a key)"
            )

    def complete(self, messages: list[dict[str, str]], n: int) -> list[str]:
        """One request for ``n`` samples (the server may return fewer); returns the reply texts."""
        body: dict[str, object] = {
            "model": self.cfg.model, "messages": messages, "temperature": self.cfg.temperature, "n": n,
        }  # fmt: skip
        if self.cfg.max_tokens is not None:
            body["max_tokens"] = self.cfg.max_tokens
        headers = {"Content-Type": "application/json"}
        if self.key:
            headers["Authorization"] = f"Bearer {self.key}"
        data = json.dumps(body).encode()
        last = ""
        for attempt in range(self.cfg.max_retries + 1):
            delay = self.cfg.backoff_s * 2**attempt
            try:
                request = urllib.request.Request(self.url, data=data, headers=headers, method="POST")
                with urllib.request.urlopen(request, timeout=self.cfg.timeout_s) as response:
                    raw = response.read()
                return self._parse(raw)
            except urllib.error.HTTPError as e:
                detail = e.read()[:500].decode(errors="replace").strip()
                last = f"HTTP {e.code}: {detail}"
                if e.code != 429 and e.code < 500:
                    hint = f" (check {self.cfg.api_key_env})" if e.code in (401, 403) else ""
                    raise LLMError(f"POST {self.url} failed: {last}{hint}") from None
                retry_after = e.headers.get("Retry-After", "") if e.headers else ""
                if retry_after.replace(".", "", 1).isdigit():
                    delay = max(delay, min(float(retry_after), 60.0))
            except (urllib.error.URLError, TimeoutError, ConnectionError) as e:
                reason = getattr(e, "reason", e)
                last = f"{type(reason).__name__}: {reason}" if str(reason) else type(reason).__name__
                if isinstance(reason, TimeoutError) or isinstance(e, TimeoutError):
                    last = f"timed out after {self.cfg.timeout_s:g} s"
            self.log({"event": "retry", "url": self.url, "try": attempt + 1, "error": last})
            if attempt < self.cfg.max_retries:
                time.sleep(delay)
        raise LLMError(f"POST {self.url} failed after {self.cfg.max_retries + 1} tries: {last}")

    def _parse(self, raw: bytes) -> list[str]:
        try:
            payload = json.loads(raw)
            return [(choice["message"].get("content") or "") for choice in payload["choices"]]
        except (ValueError, KeyError, TypeError, AttributeError) as e:
            raise LLMError(f"POST {self.url}: malformed chat-completions reply ({e}): {raw[:300]!r}") from None


_FENCE = re.compile(r"```[ \t]*([\w+-]*)[^\n]*\n(.*?)```", re.DOTALL)


def extract_code(reply: str) -> str | None:
    """The reply's Python code block (```python or a bare ``` fence), preferring one defining compute_reward."""
    blocks = [body for lang, body in _FENCE.findall(reply) if lang.lower() in ("", "python", "py", "python3")]
    if not blocks:
        return None
    with_reward = [b for b in blocks if "def compute_reward" in b]
    return (with_reward or blocks)[0].strip() + "\n"


def _sample_points(values: list[float], points: int = 10) -> list[float]:
    if len(values) <= points:
        return list(values)
    return [values[round(i * (len(values) - 1) / (points - 1))] for i in range(points)]


def _fmt(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in values) + "]"


def _summary(values: list[float]) -> str:
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return "no finite values"
    return f"max {max(finite):.3g}, mean {sum(finite) / len(finite):.3g}, min {min(finite):.3g}"


def feedback_text(
    metric_curve: list[float],
    component_stats: dict[str, tuple[float, float, float]],
    episode_lengths: list[float],
) -> str:
    """Eureka-style training feedback: the metric curve and episode lengths sampled ~10 times, and
    each component's (max, mean, min) per-step value."""
    lines = []
    if metric_curve:
        lines.append(f"task metric: {_fmt(_sample_points(metric_curve))} ({_summary(metric_curve)})")
    else:
        lines.append("task metric: no episode finished during training")
    for name, (high, mean, low) in component_stats.items():
        lines.append(f"{name}: max {high:.3g}, mean {mean:.3g}, min {low:.3g}")
    if episode_lengths:
        lines.append(f"episode length: {_fmt(_sample_points(episode_lengths))} ({_summary(episode_lengths)})")
    return "\n".join(lines) + "\n\n" + prompts.FEEDBACK_NOTE


class LLMGenerator:
    """Samples reward candidates for ``task`` from an LLM, keeping those ``validate`` accepts."""

    def __init__(self, task: object, cfg: LLMConfig, log_dir: Path, validate: Validate) -> None:
        self.task = task
        self.cfg = cfg
        self.validate = validate
        self.log_dir = Path(log_dir)
        self.code_dir = self.log_dir / "candidates"
        self.code_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = self.log_dir / "log.jsonl"
        self.client = ChatClient(cfg, self._log)
        # continue numbering after an earlier run in the same log dir, never overwrite its files
        self.count = len(list(self.code_dir.glob("*.py")))

    def _log(self, record: dict[str, object]) -> None:
        with self.log_path.open("a") as f:  # append + close per record: a crash loses nothing written
            f.write(json.dumps({"time": time.time(), **record}, default=str) + "\n")

    def messages(self, feedback: str | None = None, base_code: str | None = None) -> list[dict[str, str]]:
        """System + user prompt; with ``base_code`` the improvement prompt follows as a second user turn."""
        num_actions = getattr(self.task, "num_actions", None)
        user = prompts.USER.format(
            name=self.task.name,
            description=self.task.description,
            actions_note=f"; the policy has {num_actions} action{'s' * (num_actions != 1)}" if num_actions else "",
            state_table=prompts.state_table(self.task.reward_state_doc),
        )
        messages = [{"role": "system", "content": prompts.SYSTEM}, {"role": "user", "content": user}]
        if base_code is not None:
            note = feedback or "(no training feedback is available for this reward)"
            messages.append(
                {"role": "user", "content": prompts.IMPROVE.format(base_code=base_code.strip(), feedback=note)}
            )
        elif feedback is not None:
            raise ValueError("feedback needs the base_code it is about")
        return messages

    def _sample(self, messages: list[dict[str, str]], count: int, attempt: int) -> list[str]:
        """``count`` replies, repeating the request while the server returns fewer choices than asked."""
        replies: list[str] = []
        while len(replies) < count:
            n = count - len(replies)
            self._log({"event": "request", "attempt": attempt, "url": self.client.url, "model": self.cfg.model,
                       "n": n, "messages": messages})  # fmt: skip
            got = self.client.complete(messages, n)
            if not got:
                raise LLMError(f"POST {self.client.url} returned no choices")
            replies += got[:n]
        return replies

    def generate(self, k: int, feedback: str | None = None, base_code: str | None = None) -> GenerationResult:
        """Up to ``max_attempts`` LLM calls until ``k`` samples pass validation (fewer if they never do)."""
        messages = self.messages(feedback, base_code)
        result = GenerationResult([], [])
        accepted: list[Candidate] = []
        while len(accepted) < k and result.attempts < self.cfg.max_attempts:
            result.attempts += 1
            try:
                replies = self._sample(messages, self.cfg.samples_per_call, result.attempts)
            except LLMError as e:
                self._log({"event": "error", "attempt": result.attempts, "message": str(e)})
                raise
            batch: dict[str, str] = {}
            for index, content in enumerate(replies):
                name = f"{self.task.name}_llm{self.count:03d}"
                self.count += 1
                code = extract_code(content)
                self._log({"event": "reply", "attempt": result.attempts, "index": index, "name": name,
                           "content": content})  # fmt: skip
                if code is None:
                    result.rejected.append(Rejection(name, "no code block"))
                    self._log({"event": "rejected", "name": name, "reason": "no code block"})
                    continue
                (self.code_dir / f"{name}.py").write_text(code)
                batch[name] = code
            if not batch:
                continue
            outcomes = self.validate(batch)
            from orso_warp.sandbox import ValidationResult  # here: importing the sandbox imports torch

            for name, code in batch.items():
                outcome = outcomes.get(name) or ValidationResult(False, "validator returned no result")
                result.validation[name] = outcome
                self._log({"event": "validation", "name": name, **asdict(outcome)})
                if outcome.ok:
                    accepted.append(Candidate(name, code, {}, "llm"))
                else:
                    result.rejected.append(Rejection(name, outcome.reason, code))
        result.candidates, result.surplus = accepted[:k], accepted[k:]
        self._log({"event": "done", "accepted": [c.name for c in result.candidates],
                   "rejected": len(result.rejected), "attempts": result.attempts})  # fmt: skip
        return result


# -- feedback on the best candidate so far, from a run's history (iterative rounds, rounds.py) --------


def component_stats(history: Sequence[dict], r: int, arm: int) -> tuple[dict[str, tuple[float, float, float]], list[float]]:
    """(max, mean, min) of each reward component of arm ``arm`` in round ``r`` over the history rows'
    ``components`` (per-step means), and the arm's mean episode lengths, in step order."""
    values: dict[str, list[float]] = {}
    lengths: list[float] = []
    for row in history:
        if row.get("round", 0) != r:
            continue
        comps = (row.get("components") or {}).get(str(arm))
        if not comps:
            continue
        for name, v in comps.items():
            if v is None or not math.isfinite(v):
                continue
            if name == "episode_length":
                lengths.append(float(v))
            else:
                values.setdefault(name, []).append(float(v))
    stats = {n: (max(v), sum(v) / len(v), min(v)) for n, v in values.items() if v}
    return stats, lengths


def feedback_for(best: dict, history: Sequence[dict]) -> str:
    """Eureka-style feedback on the best-so-far: its task-metric curve, component stats, episode lengths."""
    stats, lengths = component_stats(history, best["round"], best["arm"])
    curve = [v for v in best.get("curve") or [] if v is not None and math.isfinite(v)]
    return feedback_text(curve, stats, lengths)


