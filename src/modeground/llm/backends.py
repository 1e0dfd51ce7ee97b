"""Where replies come from. Every backend has ``complete(messages) -> text``.

- ``openai``: any OpenAI-compatible chat-completions endpoint (OpenAI, vLLM, llama.cpp's
  server, Ollama's ``/v1``, LM Studio) through the official SDK; ``base_url`` picks it.
- ``anthropic``: Anthropic's messages API through the official SDK.
- ``recorded``: replies stored as files (:mod:`modeground.llm.recordings`), the default.

API keys come only from ``OPENAI_API_KEY`` / ``ANTHROPIC_API_KEY``. The SDKs retry 429s,
5xx and timeouts themselves (``max_retries``, honouring ``Retry-After``); what still fails
becomes an :class:`LLMError` whose message has the key scrubbed out.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from modeground.errors import InputError, LLMError
from modeground.llm.prompt import Message, task_of
from modeground.llm.recordings import find_recording

BACKENDS = ("recorded", "openai", "anthropic")
DEFAULT_MODELS = {"openai": "gpt-4o", "anthropic": "claude-sonnet-4-5", "recorded": "recorded"}
# Local OpenAI-compatible servers (vLLM, llama.cpp, Ollama) accept any key but the SDK wants one.
LOCAL_SERVER_KEY = "not-needed"


class Backend(Protocol):
    name: str
    model: str
    live: bool  # live replies are cached, and can be asked again with the parser's error

    def complete(self, messages: list[Message]) -> str: ...


def _sdk(module: str):
    try:
        return importlib.import_module(module)
    except ImportError:
        raise LLMError(f"the {module} backend needs its SDK: pip install 'modeground[{module}]'") from None


def _scrub(text: str, secret: str | None) -> str:
    return text.replace(secret, "***") if secret and len(secret) >= 4 else text


@dataclass
class _LiveBackend:
    model: str
    base_url: str | None = None
    timeout_s: float = 60.0
    max_retries: int = 3
    live = True

    def _failure(self, sdk, err: Exception, key: str | None) -> LLMError:
        where = f"{self.name} endpoint {self.base_url or '(default)'} (model {self.model})"
        if isinstance(err, sdk.APITimeoutError):
            why = f"timed out after {self.timeout_s:g} s, {self.max_retries} retries"
        elif isinstance(err, sdk.APIStatusError):
            why = f"answered HTTP {err.status_code}: {err.message}"
        elif isinstance(err, sdk.APIConnectionError):
            why = "could not be reached"
        else:
            why = f"failed: {err}"
        return LLMError(_scrub(f"the {where} {why}", key))


@dataclass
class OpenAIBackend(_LiveBackend):
    name = "openai"

    def complete(self, messages: list[Message]) -> str:
        sdk = _sdk("openai")
        key = os.environ.get("OPENAI_API_KEY")
        if not key and self.base_url is None:
            raise LLMError("the openai backend needs OPENAI_API_KEY in the environment, "
                           "or '--base-url' for a local OpenAI-compatible server")
        client = sdk.OpenAI(api_key=key or LOCAL_SERVER_KEY, base_url=self.base_url,
                            timeout=self.timeout_s, max_retries=self.max_retries)
        try:
            response = client.chat.completions.create(model=self.model, messages=messages, temperature=0)
        except sdk.APIError as err:
            raise self._failure(sdk, err, key) from None
        return response.choices[0].message.content or ""


@dataclass
class AnthropicBackend(_LiveBackend):
    name = "anthropic"
    max_tokens: int = 4096

    def complete(self, messages: list[Message]) -> str:
        sdk = _sdk("anthropic")
        key = os.environ.get("ANTHROPIC_API_KEY")
        if not key:
            raise LLMError("the anthropic backend needs ANTHROPIC_API_KEY in the environment")
        client = sdk.Anthropic(api_key=key, base_url=self.base_url, timeout=self.timeout_s,
                               max_retries=self.max_retries)
        system = "\n\n".join(m["content"] for m in messages if m["role"] == "system")
        turns = [m for m in messages if m["role"] != "system"]
        try:
            response = client.messages.create(model=self.model, max_tokens=self.max_tokens, system=system,
                                              messages=turns)
        except sdk.APIError as err:
            raise self._failure(sdk, err, key) from None
        return "".join(block.text for block in response.content if block.type == "text")


@dataclass
class RecordedBackend:
    """Looks up the reply recorded for the prompt's task; ``last_path`` is the file it used."""

    directory: str | Path | None = None
    name = "recorded"
    model = "recorded"
    live = False
    last_path: str | None = None

    def complete(self, messages: list[Message]) -> str:
        recording = find_recording(task_of(messages), self.directory)
        self.last_path = recording.path
        return recording.reply


def make_backend(name: str, model: str | None = None, base_url: str | None = None,
                 timeout_s: float = 60.0, max_retries: int = 3,
                 recorded_dir: str | Path | None = None) -> Backend:
    if name not in BACKENDS:
        raise InputError(f"option '--backend' is {name!r}; expected one of {', '.join(BACKENDS)}")
    if name == "recorded":
        return RecordedBackend(recorded_dir)
    live = OpenAIBackend if name == "openai" else AnthropicBackend
    return live(model or DEFAULT_MODELS[name], base_url, timeout_s, max_retries)
