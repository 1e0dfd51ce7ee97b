"""Peak memory of a run: its own process's, and that of the process with its workers.

A run's worker processes (replays, rendering, rollouts) hold a simulator each, beside the
run's own process, so what a machine must have is their sum. The kernel keeps no peak of
a sum, and a child's own peak (``RUSAGE_CHILDREN``) counts what it shared with its parent
before it started, so :class:`MemorySampler` samples the resident memory of the process
and its descendants every ``interval`` seconds (Linux ``/proc``) and keeps the largest
sum: a peak shorter than the interval can be missed.
"""

from __future__ import annotations

import os
import platform
import resource
import threading
from pathlib import Path

PAGE_MB = os.sysconf("SC_PAGE_SIZE") / 2**20 if hasattr(os, "sysconf") else 0.0


def peak_memory_mb() -> float:
    """This process's peak resident memory, in MB."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024 * 1024) if platform.system() == "Darwin" else peak / 1024


def _descendants(pid: int) -> list[int]:
    found, stack = [], [pid]
    while stack:
        parent = stack.pop()
        for tasks in Path(f"/proc/{parent}/task").glob("*/children"):
            try:
                children = [int(c) for c in tasks.read_text().split()]
            except OSError:  # the thread or process ended meanwhile
                continue
            found += children
            stack += children
    return found


def resident_mb(pids: list[int]) -> float:
    """The summed resident memory of ``pids`` now (those that have ended count 0)."""
    total = 0
    for pid in pids:
        try:
            total += int(Path(f"/proc/{pid}/statm").read_text().split()[1])
        except (OSError, IndexError, ValueError):
            continue
    return total * PAGE_MB


class MemorySampler:
    """``with MemorySampler() as sampler: ...``; then ``sampler.peak_mb`` is the largest
    sampled sum of this process's and its descendants' resident memory (None where
    ``/proc`` is not there to read)."""

    def __init__(self, interval: float = 1.0):
        self.interval = interval
        self.available = Path("/proc/self/statm").is_file()
        self.peak_mb: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def __enter__(self) -> MemorySampler:
        if self.available:
            self.peak_mb = 0.0
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        if self.available:
            self._stop.set()
            self._thread.join()

    def _sample(self) -> None:
        me = os.getpid()
        while True:
            self.peak_mb = max(self.peak_mb, resident_mb([me, *_descendants(me)]))
            if self._stop.wait(self.interval):
                return
