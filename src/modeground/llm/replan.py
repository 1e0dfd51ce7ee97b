"""Replanning: when the run-time monitor sees the task go back to an earlier mode, the
LLM is asked which step of the plan to resume from.

The prompt (``prompts/replan_*.md``) gives the plan, the mode the robot was in, the one
the monitor sees now and what was observed; the reply's ``<resume>`` section is read as
strictly as a plan (:mod:`modeground.llm.parse`): a literal, never run, whose step id must
be one of the plan's. Live replies are cached like plans; the recorded backend reads
``recorded/replan/<name>.txt``, one reply per situation (``previous -> current``, step
ids from 1), the same whatever was observed.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from modeground.errors import InputError, LLMError
from modeground.llm.parse import ReplyError, _literal, _quote, _section, _step_id
from modeground.llm.planner import LLMConfig, UnusableReplies, complete_parsed
from modeground.llm.prompt import Message, _template
from modeground.llm.recordings import normalise_task
from modeground.spec import TaskSpec


@dataclass(frozen=True)
class Resume:
    """The reply: resume from mode ``mode`` (0-based), because ``reason``."""

    mode: int
    reason: str


def replan_messages(spec: TaskSpec, previous: int, current: int, observation: str) -> list[Message]:
    """The prompt for a setback from mode ``previous`` to ``current`` (0-based)."""
    steps = [{"id": k + 1, "desc": m.description or m.name} for k, m in enumerate(spec.modes)]
    user = _template("replan_user.md").substitute(
        task=spec.task, steps=repr(steps), previous=previous + 1, previous_desc=steps[previous]["desc"],
        current=current + 1, current_desc=steps[current]["desc"], observation=observation)
    return [{"role": "system", "content": _template("replan_system.md").template},
            {"role": "user", "content": user}]


def parse_resume(text: str, num_modes: int) -> Resume:
    """The ``<resume>`` section of ``text`` -> the mode (0-based). Accepts a bare id, a dict
    with 'id' (or 'step') and an optional 'reason', JSON or Python, prose and fences around
    it; raises :class:`~modeground.llm.parse.ReplyError` otherwise."""
    body = _section(text, "resume")
    value = int(body) if body is not None and body.strip().isdigit() else _literal(text, "resume")
    if isinstance(value, dict):
        keys = [k for k in ("id", "step") if k in value]
        if not keys:
            raise ReplyError(f"the <resume> section {_quote(repr(value))} has no 'id'")
        step, reason = value[keys[0]], value.get("reason", "")
    elif isinstance(value, (list, tuple)):
        raise ReplyError(f"the <resume> section names {len(value)} steps; expected one: {_quote(repr(value))}")
    else:
        step, reason = value, ""
    step = _step_id(step, "the <resume> section", list(range(1, num_modes + 1)))
    return Resume(step - 1, str(reason).strip())


def _recorded_dir(directory: str | Path | None) -> Path:
    if directory:
        return Path(directory) / "replan"
    return Path(str(resources.files("modeground.llm").joinpath("recorded", "replan")))


def _header(text: str) -> dict[str, str]:
    """``key: value`` lines -> a dict."""
    return {k.strip(): v.strip() for k, v in (line.split(":", 1) for line in text.splitlines() if ":" in line)}


def recorded_reply(task: str, previous: int, current: int, directory: str | Path | None = None) -> tuple[str, str]:
    """The recorded reply for ``task``'s setback ``previous -> current`` (0-based) and its
    file. A file holds entries separated by lines ``---``: a header (``task:`` in the
    first, ``situation: 2 -> 1`` in each), a blank line, the reply."""
    folder = _recorded_dir(directory)
    situation = f"{previous + 1} -> {current + 1}"
    for path in sorted(folder.glob("*.txt")):
        entries = path.read_text().split("\n---\n")
        if normalise_task(_header(entries[0].partition("\n\n")[0]).get("task", "")) != normalise_task(task):
            continue
        for entry in entries:
            header, _, reply = entry.partition("\n\n")
            if _header(header).get("situation") == situation:
                return reply, str(path)
        raise InputError(f"no recorded replanning reply for the setback {situation}", str(path))
    raise InputError(f"no recorded replanning replies for the task {task!r}; ask a live model with "
                     "'--backend openai' or '--backend anthropic'", str(folder))


class Replanner:
    """Asks ``llm`` which mode to resume after a setback; one answer per prompt and process
    (and, for live backends, in the reply cache across runs). Callable as the monitor's
    ``resume(previous, current, state)``, with ``observe(state) -> str`` describing the state."""

    def __init__(self, spec: TaskSpec, llm: LLMConfig, observe=lambda state: "nothing more"):
        self.spec, self.llm, self.observe = spec, llm, observe
        self._answers: dict[str, Resume] = {}

    def __getstate__(self) -> dict:  # answers stay in the process that got them
        return {**self.__dict__, "_answers": {}}

    def __call__(self, previous: int, current: int, state) -> tuple[int, str]:
        answer = self.ask(previous, current, self.observe(state))
        return answer.mode, answer.reason

    def ask(self, previous: int, current: int, observation: str) -> Resume:
        messages = replan_messages(self.spec, previous, current, observation)
        key = messages[-1]["content"] if self.llm.backend != "recorded" else f"{previous}->{current}"
        if key not in self._answers:
            self._answers[key] = self._reply(messages, previous, current)
        return self._answers[key]

    def _reply(self, messages: list[Message], previous: int, current: int) -> Resume:
        if self.llm.backend == "recorded":
            reply, path = recorded_reply(self.spec.task, previous, current, self.llm.recorded_dir)
            try:
                return parse_resume(reply, self.spec.num_modes)
            except ReplyError as err:
                raise InputError(f"the recorded replanning reply cannot be used: {err}", path) from None
        backend = self.llm.make_backend()
        try:
            resume, _, _ = complete_parsed(backend, self.llm.make_cache(), messages,
                                           lambda reply: parse_resume(reply, self.spec.num_modes), self.llm.repairs,
                                           "replan_repair.md")
        except UnusableReplies as failed:
            raise LLMError(f"{backend.name} ({backend.model}) gave no usable <resume> section: "
                           f"{failed.error}") from None
        return resume
