"""The live backends against a local server speaking the real wire protocols; the cache,
repairs, failures and that no API key reaches a file, a message or the output."""

import json
import sys

import numpy as np
import pytest
from .llm_server import FakeLLMServer, Scripted
from typer.testing import CliRunner

from modeground.cli import app
from modeground.errors import LLMError
from modeground.llm.backends import AnthropicBackend, OpenAIBackend, RecordedBackend, make_backend
from modeground.llm.cache import ReplyCache
from modeground.llm.planner import plan_task
from modeground.llm.recordings import find_recording

CAN = find_recording("move the can from tray 1 to tray 2")
OPENAI_KEY, ANTHROPIC_KEY = "sk-test-openai-7f3a9c", "sk-ant-test-51be0d"


@pytest.fixture(autouse=True)
def keys(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", OPENAI_KEY)
    monkeypatch.setenv("ANTHROPIC_API_KEY", ANTHROPIC_KEY)


def backend_for(kind: str, server: FakeLLMServer, timeout_s: float = 5.0, max_retries: int = 3):
    if kind == "openai":
        return OpenAIBackend("test-model", server.url + "/v1", timeout_s, max_retries)
    return AnthropicBackend("test-model", server.url, timeout_s, max_retries)


@pytest.mark.parametrize("kind", ["openai", "anthropic"])
def test_retries_a_429_and_a_500_then_plans(kind, tmp_path):
    with FakeLLMServer(CAN.reply, [Scripted(429), Scripted(500)]) as server:
        result = plan_task(CAN.task, CAN.features, backend_for(kind, server), ReplyCache(tmp_path))
    assert result.spec.num_modes == 3 and result.source == "live"
    assert len(server.requests) == 3
    request = server.requests[-1]
    assert request.body["model"] == "test-model"
    if kind == "openai":
        assert request.path == "/v1/chat/completions"
        assert request.headers["authorization"] == f"Bearer {OPENAI_KEY}"
        assert [m["role"] for m in request.body["messages"]] == ["system", "user"]
    else:
        assert request.path == "/v1/messages"
        assert ANTHROPIC_KEY in (request.headers.get("x-api-key", ""), request.headers.get("authorization", "")[7:])
        assert "<plan>" in request.body["system"] and request.body["max_tokens"] > 0
        assert [m["role"] for m in request.body["messages"]] == ["user"]
    assert CAN.task in request.body["messages"][-1]["content"]


@pytest.mark.parametrize("kind", ["openai", "anthropic"])
def test_a_timeout_fails_clearly(kind):
    with FakeLLMServer(CAN.reply, [Scripted(delay_s=3), Scripted(delay_s=3)]) as server:
        with pytest.raises(LLMError, match="timed out after 0.3 s"):
            backend_for(kind, server, timeout_s=0.3, max_retries=1).complete([{"role": "user", "content": "hi"}])
    assert len(server.requests) == 2  # the first try and one retry


@pytest.mark.parametrize("kind", ["openai", "anthropic"])
def test_persistent_server_errors_fail_without_the_key(kind):
    with FakeLLMServer(CAN.reply, [Scripted(500)] * 3) as server:
        with pytest.raises(LLMError) as err:
            backend_for(kind, server, max_retries=2).complete([{"role": "user", "content": "hi"}])
    assert "HTTP 500" in str(err.value) and server.url in str(err.value)
    assert OPENAI_KEY not in str(err.value) and ANTHROPIC_KEY not in str(err.value)


def test_the_cache_answers_a_second_run(tmp_path):
    cache = ReplyCache(tmp_path)
    with FakeLLMServer(CAN.reply) as server:
        first = plan_task(CAN.task, CAN.features, backend_for("openai", server), cache)
        second = plan_task(CAN.task, CAN.features, backend_for("openai", server), cache)
    assert len(server.requests) == 1
    assert second.source.startswith("cache ") and second.spec == first.spec
    entry = json.loads(next(tmp_path.rglob("*.json")).read_text())
    assert entry["backend"] == "openai" and entry["model"] == "test-model" and entry["reply"] == CAN.reply
    assert len(entry["prompt_sha256"]) == 64


def test_a_reply_that_does_not_parse_goes_back_with_the_error(tmp_path):
    broken = CAN.reply.replace("'gripper_state']", "'can_velocity']")
    with FakeLLMServer(CAN.reply, [Scripted(reply=broken)]) as server:
        result = plan_task(CAN.task, CAN.features, backend_for("anthropic", server), ReplyCache(tmp_path))
    assert result.replies == (broken, CAN.reply)
    repair = server.requests[1].body["messages"]
    assert [m["role"] for m in repair] == ["user", "assistant", "user"]
    assert repair[1]["content"] == broken
    assert "selects 'can_velocity', which is not an available feature" in repair[2]["content"]


def test_after_the_repairs_it_fails_and_keeps_the_replies(tmp_path):
    with FakeLLMServer("I am not sure what you mean.") as server:
        with pytest.raises(LLMError, match="gave no usable plan in 2 replies") as err:
            plan_task(CAN.task, CAN.features, backend_for("openai", server), ReplyCache(tmp_path), repairs=1)
    kept = list((tmp_path / "failed").glob("*.json"))
    assert len(kept) == 1 and str(kept[0]) in str(err.value)
    assert json.loads(kept[0].read_text())["replies"] == ["I am not sure what you mean."] * 2


def test_missing_key_or_sdk_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY")
    monkeypatch.delenv("ANTHROPIC_API_KEY")
    with pytest.raises(LLMError, match="OPENAI_API_KEY"):
        OpenAIBackend("m").complete([{"role": "user", "content": "hi"}])
    with pytest.raises(LLMError, match="ANTHROPIC_API_KEY"):
        AnthropicBackend("m").complete([{"role": "user", "content": "hi"}])
    monkeypatch.setitem(sys.modules, "openai", None)  # as if the extra were not installed
    with pytest.raises(LLMError, match=r"pip install 'modeground\[openai\]'"):
        OpenAIBackend("m", base_url="http://127.0.0.1:9/v1").complete([{"role": "user", "content": "hi"}])


def test_a_local_server_needs_no_key(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY")
    with FakeLLMServer(CAN.reply) as server:
        assert OpenAIBackend("llama3", server.url + "/v1").complete([{"role": "user", "content": "hi"}]) == CAN.reply


def test_recorded_backend_and_factory():
    backend = make_backend("recorded")
    assert isinstance(backend, RecordedBackend) and not backend.live
    result = plan_task(CAN.task.upper() + ".", CAN.features, backend)  # case and full stop do not matter
    assert result.source == f"recorded {CAN.path}"
    assert make_backend("openai").model == "gpt-4o"


@pytest.mark.parametrize("kind", ["openai", "anthropic"])
def test_cli_plan_live_writes_the_spec_and_leaks_no_key(kind, tmp_path):
    out, cache = tmp_path / "out" / "spec.json", tmp_path / "cache"
    runner = CliRunner()
    with FakeLLMServer(CAN.reply, [Scripted(401)]) as server:
        url = server.url + ("/v1" if kind == "openai" else "")
        args = ["plan", CAN.task, "--features", ",".join(CAN.features), "--backend", kind, "--model", "m",
                "--base-url", url, "--cache-dir", str(cache), "--out", str(out)]
        refused = runner.invoke(app, args)
        assert refused.exit_code == 1 and "HTTP 401" in refused.output and not out.exists()
        result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "hold_can_above_tray" in result.output and "feasibility matrix" in result.output
    spec = json.loads(out.read_text())
    np.testing.assert_array_equal(spec["feasibility_matrix"], [[0, 0, -1], [0, 0, 0], [0, 0, 0]])
    for text in [refused.output, result.output] + [p.read_text() for p in tmp_path.rglob("*") if p.is_file()]:
        assert OPENAI_KEY not in text and ANTHROPIC_KEY not in text
