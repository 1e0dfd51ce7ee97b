"""The discrete task structure: modes, feasible transitions and the feasibility matrix.

The feasibility matrix follows the paper: ``F[i, i] = 0``; ``F[i, j] = 0`` for a feasible
direct transition; otherwise ``F[i, j] = -(d(i, j) - 1)``, the number of modes skipped on
the shortest path ``d``.  A pair with no path at all gets ``-(K - 1)``, one step worse than
the worst finite entry ``-(K - 2)``, so it is penalised at least as much as any skip.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from modeground.errors import InputError
from modeground.io import read_json, write_json_atomic


@dataclass(frozen=True)
class Mode:
    name: str
    description: str = ""


@dataclass(frozen=True)
class TaskSpec:
    """K modes in plan order (mode 0 first, mode K-1 the goal) and the feasible direct
    transitions between them.

    ``allow_reversal`` makes every transition back to an earlier mode feasible (dropping
    an object returns to reaching it), which gives the paper's zero lower triangle.
    """

    modes: tuple[Mode, ...]
    transitions: tuple[tuple[int, int], ...]
    allow_reversal: bool = True
    task: str = ""
    features: tuple[str, ...] = ()
    goals: tuple[str, ...] = ()
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        self._validate()

    @property
    def num_modes(self) -> int:
        return len(self.modes)

    @classmethod
    def chain(cls, num_modes: int, names: list[str] | None = None, **kwargs) -> TaskSpec:
        """The linear plan 0 -> 1 -> ... -> K-1."""
        names = names or [f"mode_{k}" for k in range(num_modes)]
        modes = tuple(Mode(n) for n in names)
        transitions = tuple((k, k + 1) for k in range(num_modes - 1))
        return cls(modes=modes, transitions=transitions, **kwargs)

    def _fail(self, message: str) -> None:
        raise InputError(message, self.source)

    def _validate(self) -> None:
        k = self.num_modes
        if k < 2:
            self._fail(f"field 'modes' has {k} mode(s); a task needs at least 2")
        for i, j in self.transitions:
            if not (0 <= i < k and 0 <= j < k):
                self._fail(f"field 'transitions' has [{i}, {j}]; mode ids must lie in 0..{k - 1}")
            if i == j:
                self._fail(f"field 'transitions' has the self-transition [{i}, {j}]; list only i != j")
        if self.goals and len(self.goals) != k:
            self._fail(f"field 'goals' has {len(self.goals)} entries; expected one per mode ({k})")
        if self.features:
            unknown = [g for g in self.goals if g not in self.features]
            if unknown:
                self._fail(f"field 'goals' names {unknown[0]!r}, which is not in 'features'")
        if not np.isfinite(shortest_paths(k, self.edges())[0, k - 1]):
            self._fail(f"field 'transitions' gives no path from the first mode (0) to the last ({k - 1})")

    def edges(self) -> set[tuple[int, int]]:
        """All feasible direct transitions, reversals included."""
        edges = set(self.transitions)
        if self.allow_reversal:
            edges |= {(i, j) for i in range(self.num_modes) for j in range(i)}
        return edges

    def feasibility_matrix(self) -> np.ndarray:
        """``(K, K) float32``: 0 where feasible, ``-(d - 1)`` otherwise (see module doc)."""
        k = self.num_modes
        dist = shortest_paths(k, self.edges())
        matrix = np.where(np.isfinite(dist), -(dist - 1.0), -(k - 1.0))
        matrix[dist <= 1] = 0.0
        return matrix.astype(np.float32)

    def with_modes_dropped(self, count: int = 1) -> TaskSpec:
        """A linear chain with ``count`` fewer modes: the paper's wrong-feasibility ablation."""
        return TaskSpec.chain(self.num_modes - count, allow_reversal=self.allow_reversal, task=self.task)

    # --- file I/O (the task spec file of the README's 'File formats') ------------------

    def to_dict(self) -> dict:
        return {
            "task": self.task,
            "modes": [{"name": m.name, "description": m.description} for m in self.modes],
            "transitions": [list(t) for t in self.transitions],
            "allow_reversal": self.allow_reversal,
            "features": list(self.features),
            "goals": list(self.goals),
            "feasibility_matrix": self.feasibility_matrix().astype(int).tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict, source: str | None = None) -> TaskSpec:
        def fail(message: str):
            raise InputError(message, source)

        if not isinstance(data, dict):
            fail("expected a JSON object with 'modes' and 'transitions'")
        for key in ("modes", "transitions"):
            if key not in data:
                fail(f"missing field {key!r}")
        modes = []
        for n, m in enumerate(data["modes"]):
            if isinstance(m, str):
                m = {"name": m}
            if not isinstance(m, dict) or not isinstance(m.get("name"), str):
                fail(f"field 'modes[{n}]' must be an object with a string 'name'")
            modes.append(Mode(m["name"], str(m.get("description", ""))))
        transitions = []
        for n, t in enumerate(data["transitions"]):
            if not (isinstance(t, (list, tuple)) and len(t) == 2 and all(isinstance(v, int) for v in t)):
                fail(f"field 'transitions[{n}]' must be a pair of integer mode ids, got {t!r}")
            transitions.append((t[0], t[1]))
        spec = cls(
            modes=tuple(modes),
            transitions=tuple(transitions),
            allow_reversal=bool(data.get("allow_reversal", True)),
            task=str(data.get("task", "")),
            features=tuple(data.get("features", ())),
            goals=tuple(data.get("goals", ())),
            source=source,
        )
        if "feasibility_matrix" in data:
            given = np.asarray(data["feasibility_matrix"], dtype=float)
            if given.shape != (spec.num_modes,) * 2 or not np.allclose(given, spec.feasibility_matrix()):
                fail("field 'feasibility_matrix' disagrees with 'transitions' and 'allow_reversal'; "
                     "remove it or make it the matrix they imply")
        return spec

    def save(self, path: str | Path) -> None:
        write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> TaskSpec:
        return cls.from_dict(read_json(path), source=str(path))


def shortest_paths(num_modes: int, edges: set[tuple[int, int]]) -> np.ndarray:
    """``(K, K) float``: directed hop counts by breadth-first search, ``inf`` where unreachable."""
    adjacency = [[j for (i, j) in edges if i == a] for a in range(num_modes)]
    dist = np.full((num_modes, num_modes), np.inf)
    for start in range(num_modes):
        dist[start, start] = 0
        queue = deque([start])
        while queue:
            a = queue.popleft()
            for b in adjacency[a]:
                if not np.isfinite(dist[start, b]):
                    dist[start, b] = dist[start, a] + 1
                    queue.append(b)
    return dist


def plan_success(modes: np.ndarray, allowed: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
    """``modes: (N, T) int`` -> ``(N,) bool``: starts in mode 0, ends in mode K-1 and takes
    only transitions that ``allowed: (K, K) bool`` permits (the diagonal counts as allowed);
    ``lengths: (N,)`` valid steps per trajectory, the rest is padding."""
    n, t = modes.shape
    lengths = np.full(n, t) if lengths is None else np.asarray(lengths)
    allowed = allowed | np.eye(len(allowed), dtype=bool)
    ok = allowed[modes[:, :-1], modes[:, 1:]]
    valid = np.arange(t - 1)[None, :] < (lengths - 1)[:, None]
    last = modes[np.arange(n), lengths - 1]
    return (modes[:, 0] == 0) & (last == len(allowed) - 1) & (ok | ~valid).all(axis=1)

