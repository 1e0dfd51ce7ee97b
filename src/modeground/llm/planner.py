"""From a task description to a :class:`TaskSpec`: prompt, (cached) reply, parse, repair."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from modeground.errors import InputError, LLMError
from modeground.io import write_json_atomic
from modeground.llm.backends import Backend, make_backend
from modeground.llm.cache import ReplyCache, default_cache_dir, prompt_hash
from modeground.llm.parse import ReplyError, parse_reply
from modeground.llm.prompt import plan_messages, repair_messages
from modeground.spec import TaskSpec


@dataclass(frozen=True)
class LLMConfig:
    """Which model writes the plan; ``repairs``: how often a reply that does not parse is
    sent back with the parser's error; ``max_retries``: HTTP retries (429, 5xx, timeouts)."""

    backend: str = "recorded"
    model: str | None = None
    base_url: str | None = None
    repairs: int = 2
    timeout_s: float = 60.0
    max_retries: int = 3
    recorded_dir: str | None = None
    cache_dir: str | None = None

    def make_backend(self) -> Backend:
        return make_backend(self.backend, self.model, self.base_url, self.timeout_s, self.max_retries,
                            self.recorded_dir)

    def make_cache(self) -> ReplyCache:
        return ReplyCache(self.cache_dir or default_cache_dir())


@dataclass(frozen=True)
class PlanResult:
    spec: TaskSpec
    notes: tuple[str, ...]
    replies: tuple[str, ...]  # every reply, the usable one last
    source: str  # "recorded FILE", "cache FILE" or "live"


def _check_features(features) -> list[str]:
    features = [f.strip() for f in features]
    if not features or not all(features):
        raise InputError("option '--features' must list at least one feature name, comma separated")
    duplicates = sorted({f for f in features if features.count(f) > 1})
    if duplicates:
        raise InputError(f"option '--features' lists {duplicates[0]!r} more than once")
    return features


def plan_task(task: str, features, backend: Backend, cache: ReplyCache | None = None, repairs: int = 2,
              descriptions: dict[str, str] | None = None) -> PlanResult:
    """Asks ``backend`` for the plan of ``task`` given the available ``features`` (with
    ``descriptions`` of some, where given); a reply that does not parse goes back with the
    error up to ``repairs`` times (live backends)."""
    features = _check_features(features)
    if not task.strip():
        raise InputError("the task description is empty")
    messages = plan_messages(task, features, descriptions)
    try:
        parsed, replies, source = complete_parsed(backend, cache, messages,
                                                  lambda reply: parse_reply(reply, features, task=task.strip()),
                                                  repairs)
    except ReplyError as err:
        raise InputError(f"the recorded reply cannot be used: {err}", getattr(backend, "last_path", None)) from None
    except UnusableReplies as failed:
        kept = _keep_failed(cache, backend, failed.messages, failed.replies)
        raise LLMError(f"{backend.name} ({backend.model}) gave no usable plan in {len(failed.replies)} replies; the "
                       f"last one failed because {failed.error}; {kept}") from None
    return PlanResult(parsed.spec, parsed.notes, tuple(replies), source)


class UnusableReplies(Exception):
    """A live backend's replies, none of which parsed: ``error`` the last one's, ``messages``
    the conversation after the last repair request."""

    def __init__(self, error: str, replies: list[str], messages: list):
        super().__init__(error)
        self.error, self.replies, self.messages = error, replies, messages


def complete_parsed(backend: Backend, cache: ReplyCache | None, messages, parse, repairs: int,
                    repair_template: str = "repair.md"):
    """``(parse(reply), replies, source)`` of the first reply that parses. A live backend's
    reply that raises :class:`ReplyError` goes back with the error (``prompts/repair_template``)
    up to ``repairs`` times, then :class:`UnusableReplies`; a recorded one's error is raised."""
    replies: list[str] = []
    for _ in range(1 + (repairs if backend.live else 0)):
        reply, source = _complete(backend, cache, messages)
        replies.append(reply)
        try:
            return parse(reply), replies, source
        except ReplyError as err:
            if not backend.live:
                raise
            error = str(err)
            messages = repair_messages(messages, reply, error, repair_template)
    raise UnusableReplies(error, replies, messages)


def _complete(backend: Backend, cache: ReplyCache | None, messages) -> tuple[str, str]:
    if not backend.live:
        reply = backend.complete(messages)
        return reply, f"recorded {getattr(backend, 'last_path', None)}"
    if cache is not None and (reply := cache.get(backend.name, backend.model, messages)) is not None:
        return reply, f"cache {cache.path(backend.name, backend.model, messages)}"
    reply = backend.complete(messages)
    if cache is not None:
        cache.put(backend.name, backend.model, messages, reply)
    return reply, "live"


def _keep_failed(cache: ReplyCache | None, backend: Backend, messages, replies: list[str]) -> str:
    if cache is None:
        return "no cache directory, so the replies were not kept"
    path = Path(cache.directory) / "failed" / f"{time.strftime('%Y%m%d-%H%M%S')}-{prompt_hash(messages)[:12]}.json"
    write_json_atomic(path, {"backend": backend.name, "model": backend.model, "messages": messages,
                             "replies": replies})
    return f"the raw replies are in {path}"
