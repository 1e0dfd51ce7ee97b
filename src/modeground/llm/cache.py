"""Live replies on disk, keyed by (backend, model, prompt hash): a rerun makes no call."""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

from modeground.io import write_json_atomic
from modeground.llm.prompt import Message


def default_cache_dir() -> Path:
    """``$MODEGROUND_CACHE_DIR``, else ``$XDG_CACHE_HOME/modeground/llm`` (``~/.cache`` by default)."""
    if os.environ.get("MODEGROUND_CACHE_DIR"):
        return Path(os.environ["MODEGROUND_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "modeground" / "llm"


def prompt_hash(messages: list[Message]) -> str:
    return hashlib.sha256(json.dumps(messages, sort_keys=True).encode()).hexdigest()


class ReplyCache:
    def __init__(self, directory: str | Path):
        self.directory = Path(directory)

    def path(self, backend: str, model: str, messages: list[Message]) -> Path:
        safe_model = re.sub(r"[^A-Za-z0-9_.-]+", "_", model)
        return self.directory / backend / safe_model / f"{prompt_hash(messages)}.json"

    def get(self, backend: str, model: str, messages: list[Message]) -> str | None:
        path = self.path(backend, model, messages)
        try:
            entry = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            return None
        return entry.get("reply") if entry.get("messages") == messages else None

    def put(self, backend: str, model: str, messages: list[Message], reply: str) -> Path:
        path = self.path(backend, model, messages)
        write_json_atomic(path, {"backend": backend, "model": model, "prompt_sha256": prompt_hash(messages),
                                 "messages": messages, "reply": reply})
        return path
