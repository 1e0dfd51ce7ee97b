"""Recorded replies: one text file per task, so plans work offline and reproducibly.

A recording is a header of ``key: value`` lines (``task``, ``features``), a blank line and
the reply exactly as a model would write it. The shipped ones (``recorded/`` beside this
file) cover the 2D navigation tasks with 3, 4 and 5 modes and robosuite Lift, Can and
Square; ``directory`` points at your own.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from modeground.errors import InputError


@dataclass(frozen=True)
class Recording:
    name: str
    task: str
    features: tuple[str, ...]
    reply: str
    path: str


def normalise_task(task: str) -> str:
    """Case, spacing and a final full stop do not make a different task."""
    return " ".join(task.lower().split()).rstrip(".")


def _shipped_directory() -> Path:
    return Path(str(resources.files("modeground.llm").joinpath("recorded")))


def read_recording(path: Path) -> Recording:
    text = path.read_text()
    header, _, reply = text.partition("\n\n")
    fields = dict(re.findall(r"^(\w+):\s*(.*)$", header, flags=re.M))
    if "task" not in fields:
        raise InputError("a recorded reply starts with a 'task: ...' line, then a blank line, then the reply",
                         str(path))
    features = tuple(f.strip() for f in fields.get("features", "").split(",") if f.strip())
    return Recording(path.stem, fields["task"].strip(), features, reply, str(path))


def load_recordings(directory: str | Path | None = None) -> list[Recording]:
    directory = Path(directory) if directory else _shipped_directory()
    if not directory.is_dir():
        raise InputError("no such directory of recorded replies", str(directory))
    return [read_recording(p) for p in sorted(directory.glob("*.txt"))]


def find_recording(task: str, directory: str | Path | None = None) -> Recording:
    recordings = load_recordings(directory)
    for recording in recordings:
        if normalise_task(recording.task) == normalise_task(task):
            return recording
    known = "; ".join(repr(r.task) for r in recordings) or "none"
    raise InputError(f"no recorded reply for the task {task!r} (recorded: {known}); "
                     "ask a live model with '--backend openai' or '--backend anthropic'",
                     str(directory) if directory else None)
