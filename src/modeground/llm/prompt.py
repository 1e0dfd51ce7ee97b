"""The prompt in the paper's format; the wording lives in ``prompts/*.md`` beside this file."""

from __future__ import annotations

import re
from importlib import resources
from string import Template

Message = dict[str, str]  # {"role": "system" | "user" | "assistant", "content": ...}


def _template(name: str) -> Template:
    return Template(resources.files("modeground.llm").joinpath("prompts", name).read_text())


def plan_messages(task: str, features: list[str] | tuple[str, ...],
                  descriptions: dict[str, str] | None = None) -> list[Message]:
    """The system prompt and the user prompt for ``task`` with ``features`` available; a
    feature with a description gets a comment line after the list saying what it is."""
    listed = repr(list(features)) + "".join(f"\n# {name}: {text}" for name, text in (descriptions or {}).items()
                                            if name in features)
    user = _template("user.md").substitute(task=task.strip(), features=listed)
    return [{"role": "system", "content": _template("system.md").template},
            {"role": "user", "content": user}]


def repair_messages(messages: list[Message], reply: str, error: str, template: str = "repair.md") -> list[Message]:
    """``messages`` continued with the unusable ``reply`` and a request (``prompts/template``)
    to fix ``error``."""
    return [*messages, {"role": "assistant", "content": reply},
            {"role": "user", "content": _template(template).substitute(error=error)}]


def task_of(messages: list[Message]) -> str:
    """The task text of a plan prompt (the ``<task>`` of its first user message)."""
    first = next(m["content"] for m in messages if m["role"] == "user")
    match = re.search(r"<task>(.*?)</task>", first, flags=re.S)
    return match.group(1).strip() if match else ""
