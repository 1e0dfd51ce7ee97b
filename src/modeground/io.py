"""Atomic file writes and friendly reads: an interrupted write never leaves half a file."""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Iterator

from modeground.errors import InputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yields a temporary path beside ``path``; renames it onto ``path`` only on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would make every result private
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_json_atomic(path: str | Path, data) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n")


def read_json(path: str | Path):
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", str(path))
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise InputError(f"not valid JSON (line {err.lineno}: {err.msg})", str(path)) from None


def json_form(value):
    """``value`` (a dataclass, or what JSON can hold) as JSON reads it back, tuples as
    lists: what a saved settings file is compared against."""
    return json.loads(json.dumps(asdict(value) if is_dataclass(value) else value))


def with_defaults(saved: dict, defaults: dict) -> dict:
    """``saved`` settings with the keys they lack, at any depth, taken from ``defaults``: a
    setting added since they were saved counts at its default, which keeps the behaviour of
    the version that saved them (so its work resumes)."""
    merged = {**defaults, **saved}
    return {k: with_defaults(v, defaults[k]) if isinstance(v, dict) and isinstance(defaults.get(k), dict) else v
            for k, v in merged.items()}
