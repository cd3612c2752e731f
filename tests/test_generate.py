"""Candidate generators: parametric templates, the LLM client against a scripted loopback server."""

from __future__ import annotations

import functools
import json
import math
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from chat_server import ChatServer, Reply
from test_sandbox import make_states

from orso_warp.generate import Candidate, generate_candidates, write_candidate_set
from orso_warp.generate.llm import LLMConfig, LLMError, LLMGenerator, extract_code, feedback_text
from orso_warp.generate.parametric import ParametricGenerator
from orso_warp.sandbox import check_step_output, compile_reward, evaluate_reward, validate_rewards

LOCOMOTION_DOC = {
    "torso_position": "(N, 3) torso position, m",
    "torso_rotation": "(N, 4) torso quaternion wxyz",
    "torso_velocity": "(N, 3) torso linear velocity, world frame, m/s",
    "torso_ang_velocity": "(N, 3) torso angular velocity, rad/s",
    "up_vector": "(N, 3) torso z axis in the world",
    "heading_vector": "(N, 3) torso x axis in the world",
    "up_proj": "(N,) z of up_vector",
    "heading_proj": "(N,) cos of the angle between heading and the target direction",
    "dof_pos": "(N, 21) joint angles, rad",
    "dof_vel": "(N, 21) joint velocities, rad/s",
    "dof_pos_scaled": "(N, 21) joint angles in [-1, 1] of the joint range",
    "dof_limit_lower": "(21,) lower joint limits",
    "dof_limit_upper": "(21,) upper joint limits",
    "potentials": "(N,) -distance_to_target / dt",
    "prev_potentials": "(N,) potentials at the previous step",
    "progress": "(N,) potentials - prev_potentials, m/s",
    "target_position": "(N, 3) target position, m",
    "actions": "(N, 21) actions in [-1, 1]",
    "terminated": "(N,) bool, the episode failed this step",
    "dt": "() control step, s",
}
HUMANOID = SimpleNamespace(
    name="humanoid", description="make the humanoid run forward as fast as possible",
    reward_state_doc=LOCOMOTION_DOC, num_actions=21,
)  # fmt: skip
CARTPOLE = SimpleNamespace(
    name="cartpole", description="balance a pole on a cart so that the pole stays upright",
    reward_state_doc={
        "cart_pos": "(N,) cart position, m", "cart_vel": "(N,) cart velocity, m/s",
        "pole_angle": "(N,) pole angle, rad, 0 = upright", "pole_angvel": "(N,) pole angular velocity, rad/s",
        "actions": "(N, 1) actions in [-1, 1]", "terminated": "(N,) bool", "dt": "() control step, s",
    },
    num_actions=1,
)  # fmt: skip

VALID = """Here is a reward.

```python
import torch


def compute_reward(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    upright_temperature = 0.3
    progress = state["progress"]
    upright = torch.exp((state["up_proj"] - 1.0) / upright_temperature)
    return progress + 0.2 * upright, {"progress": progress, "upright": 0.2 * upright}
```
It rewards speed toward the target."""
VALID_BARE = VALID.replace("```python", "```")
RAISES = "```python\nimport torch\n\ndef compute_reward(state):\n    return state['speed'], {}\n```"
NAN = "```python\nimport torch\n\ndef compute_reward(state):\n    return torch.log(state['progress'] - 1e9), {}\n```"
UNSAFE = "```python\nimport os\nimport torch\n\ndef compute_reward(state):\n    return state['progress'], {}\n```"
SHAPE = "```python\nimport torch\n\ndef compute_reward(state):\n    return state['dof_pos'], {}\n```"
PROSE = "I would reward forward speed and penalize falling."


def humanoid_state(n: int = 8, j: int = 21) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    state = {k: torch.randn(n, 3, generator=g) for k in LOCOMOTION_DOC if "(N, 3)" in LOCOMOTION_DOC[k]}
    state |= {k: torch.randn(n, generator=g) for k in ("up_proj", "heading_proj", "potentials", "prev_potentials")}
    state |= {
        k: torch.randn(n, j, generator=g).clamp(-1, 1) for k in ("dof_pos", "dof_vel", "dof_pos_scaled", "actions")
    }
    state |= {"torso_rotation": torch.randn(n, 4, generator=g), "progress": torch.randn(n, generator=g)}
    state |= {"dof_limit_lower": -torch.ones(j), "dof_limit_upper": torch.ones(j), "dt": torch.tensor(0.0167)}
    state["terminated"] = torch.rand(n, generator=g) < 0.3
    return state


def cartpole_state(n: int = 8) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(2)
    state = {k: torch.randn(n, generator=g) for k in ("cart_pos", "cart_vel", "pole_angle", "pole_angvel")}
    return state | {"actions": torch.rand(n, 1, generator=g) * 2 - 1, "terminated": torch.rand(n) < 0.3,
                    "dt": torch.tensor(0.02)}  # fmt: skip


def in_process_validate(states: list[dict[str, torch.Tensor]]):
    """The sandbox's checks without its process (only for the tests' own scripted code)."""
    return lambda cands: {name: evaluate_reward(code, name, states) for name, code in cands.items()}


def blocks_of(c: Candidate) -> list[str]:
    return list(dict.fromkeys(k.split(".")[0] for k in c.params))


# ---------------------------------------------------------------------------------------------
# parametric
# ---------------------------------------------------------------------------------------------


def test_parametric_seeded_and_readable() -> None:
    a, b = ParametricGenerator(HUMANOID, seed=3).sample(6), ParametricGenerator(HUMANOID, seed=3).sample(6)
    assert [c.code for c in a] == [c.code for c in b]
    other = ParametricGenerator(HUMANOID, seed=4).sample(6)
    assert [c.code for c in a] != [c.code for c in other]
    assert len({c.name for c in a}) == 6 and all(c.origin == "parametric" for c in a)
    for c in a:
        for key, value in c.params.items():
            assert f"#   {key} = {value:.4g}" in c.code  # parameters in the header comment
        assert f"# blocks: {', '.join(blocks_of(c))}" in c.code


@pytest.mark.parametrize(("task", "make_state"), [(HUMANOID, humanoid_state), (CARTPOLE, cartpole_state)])
def test_parametric_candidates_valid_for_their_task(task, make_state) -> None:
    state = make_state()
    gen = ParametricGenerator(task, seed=0)
    cands = gen.sample(24) + gen.resample_around(gen.sample(3), 12, scale=0.5)
    goals = {"progress", "forward_velocity"} if task is HUMANOID else {"pole_upright", "pole_upright_exp"}
    seen = set()
    for c in cands:
        reward, components = compile_reward(c.code, c.name)(dict(state))
        assert check_step_output(reward, components, 8, "cpu") is None, c.code
        assert reward.dtype == torch.float32
        assert list(components) == blocks_of(c)
        assert goals & set(components), c.code
        assert torch.allclose(reward, sum(components.values()))
        seen |= set(components)
    foreign = {"pole_upright", "cart_position"} if task is HUMANOID else {"upright", "energy", "progress"}
    assert not seen & foreign
    assert len(seen) >= 6  # the sampler explores the block set


def test_resample_around_perturbs_in_log_space() -> None:
    gen = ParametricGenerator(HUMANOID, seed=1, p_toggle=0.0)
    parent = gen.sample(1)[0]
    children = gen.resample_around([parent], 20, scale=0.2)
    for child in children:
        assert blocks_of(child) == blocks_of(parent)  # no toggling at p_toggle = 0
        ratios = [abs(math.log(child.params[k] / parent.params[k])) for k in parent.params]
        assert max(ratios) < 1.2  # 6 sigma at scale 0.2
    assert len({tuple(c.params.values()) for c in children}) == 20
    toggled = ParametricGenerator(HUMANOID, seed=1, p_toggle=1.0).resample_around([parent], 20)
    assert any(blocks_of(c) != blocks_of(parent) for c in toggled)
    again = ParametricGenerator(HUMANOID, seed=1, p_toggle=1.0).resample_around([parent], 20)
    assert [c.code for c in again] == [c.code for c in toggled]
    with pytest.raises(ValueError, match="not parametric"):
        gen.resample_around([Candidate("x", "", {}, "llm")], 2)


def test_generate_candidates_parametric_writes_loadable_set(tmp_path: Path) -> None:
    states = make_states(tmp_path / "states.pt", steps=5)
    validate = functools.partial(validate_rewards, states_path=states, workdir=tmp_path / "validate")
    out = tmp_path / "rewards" / "humanoid-gen"
    paths = generate_candidates(HUMANOID, "parametric", 4, out, seed=7, validate=validate)
    assert [p.parent for p in paths] == [out] * 4 and all(p.suffix == ".py" for p in paths)
    manifest = json.loads((out / "candidates.json").read_text())
    assert list(manifest) == [p.stem for p in paths]
    for p in paths:
        entry = manifest[p.stem]
        assert entry["origin"] == "parametric" and entry["validation"]["ok"] and entry["params"]
        compile_reward(p.read_text(), p.stem)
    with pytest.raises(FileExistsError, match="already holds candidates"):
        generate_candidates(HUMANOID, "parametric", 2, out, seed=8)
    assert len(generate_candidates(HUMANOID, "parametric", 2, out, seed=8, overwrite=True)) == 2
    assert len(list(out.glob("*.py"))) == 2
    with pytest.raises(ValueError, match="plain file stem"):
        write_candidate_set([Candidate("_hidden", "x")], tmp_path / "bad")


# ---------------------------------------------------------------------------------------------
# LLM
# ---------------------------------------------------------------------------------------------


def records(log_dir: Path, event: str | None = None) -> list[dict]:
    lines = [json.loads(line) for line in (log_dir / "log.jsonl").read_text().splitlines()]
    return [r for r in lines if event is None or r["event"] == event]


def cfg(server: ChatServer, **kw) -> LLMConfig:
    return LLMConfig(**({"base_url": server.url, "model": "test-model", "backoff_s": 0.01} | kw))


def test_llm_rejection_sampling_through_the_sandbox(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TEST_LLM_KEY", "sk-test")
    states = make_states(tmp_path / "states.pt", steps=5)
    validate = functools.partial(validate_rewards, states_path=states, timeout_s=10, workdir=tmp_path / "v")
    script = [
        Reply([VALID, RAISES, NAN, PROSE]),
        Reply([VALID_BARE]),  # fewer choices than n: the client asks again for the rest
        Reply([UNSAFE, SHAPE, VALID]),
    ]
    log_dir = tmp_path / "log"
    with ChatServer(script) as server:
        gen = LLMGenerator(HUMANOID, cfg(server, api_key_env="TEST_LLM_KEY", samples_per_call=4), log_dir, validate)
        result = gen.generate(k=2)
    assert result.attempts == 2
    assert [c.name for c in result.candidates] == ["humanoid_llm000", "humanoid_llm004"]
    assert [c.name for c in result.surplus] == ["humanoid_llm007"]
    reasons = {r.name: r.reason for r in result.rejected}
    assert reasons["humanoid_llm001"].startswith("raised KeyError: 'speed' (line 4")
    assert reasons["humanoid_llm002"] == "reward has NaN (recorded step 0)"
    assert reasons["humanoid_llm003"] == "no code block"
    assert reasons["humanoid_llm005"] == "unsafe: import of 'os' (line 1)"
    assert reasons["humanoid_llm006"].startswith("reward has shape (16, 21), expected (16,)")
    assert [r.body["n"] for r in server.requests] == [4, 4, 3]
    assert all(r.headers["Authorization"] == "Bearer sk-test" for r in server.requests)
    system, user = server.requests[0].body["messages"]
    assert "compute_reward" in system["content"] and "temperature" in system["content"]
    assert user["content"].endswith("Write a reward function for the following task: " + HUMANOID.description)
    assert "- `up_proj`: (N,) z of up_vector" in user["content"]
    # everything is on disk: prompts, raw replies, code, validation
    assert len(records(log_dir, "request")) == 3 and len(records(log_dir, "reply")) == 8
    assert records(log_dir, "request")[0]["messages"][1]["content"] == user["content"]
    assert {r["name"]: r["ok"] for r in records(log_dir, "validation")} == {
        f"humanoid_llm{i:03d}": i in (0, 4, 7) for i in (0, 1, 2, 4, 5, 6, 7)
    }
    assert records(log_dir, "reply")[3]["content"] == PROSE
    assert len(list((log_dir / "candidates").glob("*.py"))) == 7


def test_llm_retries_server_error_then_succeeds(tmp_path: Path) -> None:
    validate = in_process_validate([humanoid_state()])
    with ChatServer([Reply(status=500), Reply(status=429, headers={"Retry-After": "0"}), Reply([VALID])]) as server:
        result = LLMGenerator(HUMANOID, cfg(server, samples_per_call=1), tmp_path, validate).generate(1)
    assert [c.origin for c in result.candidates] == ["llm"] and len(server.requests) == 3
    assert [r["error"].split(":")[0] for r in records(tmp_path, "retry")] == ["HTTP 500", "HTTP 429"]
    assert "Authorization" not in server.requests[0].headers  # loopback: no key needed


def test_llm_timeout_retried_then_clear_error(tmp_path: Path) -> None:
    script = [Reply([VALID], delay_s=1.5), Reply([VALID], delay_s=1.5)]
    with ChatServer(script) as server:
        gen = LLMGenerator(HUMANOID, cfg(server, timeout_s=0.3, max_retries=1), tmp_path, lambda c: {})
        start = time.perf_counter()
        with pytest.raises(LLMError, match=r"chat/completions failed after 2 tries: timed out after 0.3 s") as err:
            gen.generate(1)
    assert server.url in str(err.value)
    assert time.perf_counter() - start < 1.5
    assert records(tmp_path, "error")[0]["message"] == str(err.value)


def test_llm_unauthorized_is_immediate(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", "sk-wrong")
    with ChatServer([Reply(status=401), Reply([VALID])]) as server:
        gen = LLMGenerator(HUMANOID, cfg(server), tmp_path, lambda c: {})
        with pytest.raises(LLMError, match=r"failed: HTTP 401: .*scripted 401.*\(check OPENAI_API_KEY\)"):
            gen.generate(1)
    assert len(server.requests) == 1


def test_llm_missing_key_names_the_variable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ORSO_TEST_MISSING_KEY", raising=False)
    llm_cfg = LLMConfig(base_url="https://llm.example.com/v1", api_key_env="ORSO_TEST_MISSING_KEY")
    with pytest.raises(LLMError, match="ORSO_TEST_MISSING_KEY is not set"):
        LLMGenerator(HUMANOID, llm_cfg, tmp_path, lambda c: {})


def test_llm_improvement_prompt_and_giving_up(tmp_path: Path) -> None:
    feedback = feedback_text([0.01 * i for i in range(100)], {"progress": (2.0, 0.5, -1.0)}, [100.0, 200.0])
    base = extract_code(VALID)
    with ChatServer([Reply([PROSE]), Reply([PROSE])]) as server:
        gen = LLMGenerator(HUMANOID, cfg(server, samples_per_call=1, max_attempts=2), tmp_path, lambda c: {})
        result = gen.generate(3, feedback=feedback, base_code=base)
    assert result.candidates == [] and result.attempts == 2
    assert [r.reason for r in result.rejected] == ["no code block"] * 2
    messages = server.requests[0].body["messages"]
    assert [m["role"] for m in messages] == ["system", "user", "user"]
    assert base.strip() in messages[2]["content"] and feedback in messages[2]["content"]
    assert records(tmp_path, "done")[-1]["attempts"] == 2


def test_generate_candidates_llm(tmp_path: Path) -> None:
    out = tmp_path / "gen"
    with ChatServer([Reply([VALID, PROSE, VALID_BARE])]) as server:
        paths = generate_candidates(
            HUMANOID, "llm", 2, out, llm_cfg=cfg(server, samples_per_call=3),
            validate=in_process_validate([humanoid_state()]),
        )  # fmt: skip
    assert [p.name for p in paths] == ["humanoid_llm000.py", "humanoid_llm002.py"]
    assert sorted(p.name for p in out.glob("*.py")) == [p.name for p in paths]  # logs stay in _llm_log/
    assert (out / "_llm_log" / "log.jsonl").exists()
    manifest = json.loads((out / "candidates.json").read_text())
    assert manifest["humanoid_llm000"]["origin"] == "llm" and manifest["humanoid_llm000"]["validation"]["ok"]
    with pytest.raises(ValueError, match="needs a validate"):
        generate_candidates(HUMANOID, "llm", 1, tmp_path / "x", llm_cfg=cfg(server))


def test_feedback_text_samples_the_curve() -> None:
    text = feedback_text([float(i) for i in range(101)], {"upright": (1.0, 0.75, 0.5)}, [float(i) for i in range(50)])
    metric_line, component_line, length_line = text.splitlines()[:3]
    assert metric_line == ("task metric: [0, 11, 22, 33, 44, 56, 67, 78, 89, 100] (max 100, mean 50, min 0)")
    assert component_line == "upright: max 1, mean 0.75, min 0.5"
    assert length_line.startswith("episode length: [0, 5, 11,")
    assert "no episode finished" in feedback_text([], {}, [])


def test_extract_code() -> None:
    assert extract_code(VALID).startswith("import torch\n\n\ndef compute_reward")
    assert extract_code(VALID_BARE) == extract_code(VALID)
    two = "```python\nX = 1\n```\ntext\n```python\ndef compute_reward(s):\n    pass\n```"
    assert extract_code(two) == "def compute_reward(s):\n    pass\n"
    assert extract_code(PROSE) is None
    assert extract_code('```json\n{"a": 1}\n```') is None
    assert extract_code("```python\ndef compute_reward(s):\n") is None  # truncated reply
