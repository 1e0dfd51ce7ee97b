"""The 2D polygon navigation task: task file, ground-truth modes and the success oracle.

Mode 0 is free space; mode k >= 1 is polygon k (file order); the last polygon is the goal.
A state's true mode is the first polygon that covers it (boundary included), else 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Polygon

from modeground.errors import InputError
from modeground.io import read_json, write_json_atomic
from modeground.spec import TaskSpec, plan_success

FEATURES = ("x", "y")
# Neighbouring polygons in the authors' tasks share edges only up to float error.
OVERLAP_TOLERANCE = 1e-6
EDGE_TOLERANCE = 1e-6


@dataclass
class PolygonTask:
    """``bounds: (2, 2)`` rows ``[min, max]`` per axis; ``polygons``: list of ``(V, 2)`` vertex arrays."""

    bounds: np.ndarray
    polygons: list[np.ndarray]

    def __post_init__(self) -> None:
        self.bounds = np.asarray(self.bounds, dtype=np.float64)
        self.polygons = [np.asarray(p, dtype=np.float64) for p in self.polygons]
        self.shapes = [Polygon(p) for p in self.polygons]
        for shape in self.shapes:
            shapely.prepare(shape)

    @property
    def num_modes(self) -> int:
        return len(self.polygons) + 1

    @property
    def goal_mode(self) -> int:
        return len(self.polygons)

    def description(self) -> str:
        """The task in words, as an LLM is asked for its plan (and as the recordings know it)."""
        polygons = ", ".join(str(k) for k in range(1, self.num_modes))
        return (f"move a point robot from free space through the polygons {polygons} in this order; "
                "the last polygon is the goal")

    def spec(self) -> TaskSpec:
        """The linear plan free space -> polygon 1 -> ... -> goal, reversals allowed."""
        names = ["free_space"] + [f"polygon_{k}" for k in range(1, self.num_modes)]
        return TaskSpec.chain(self.num_modes, names=names, task=self.description(), features=FEATURES)

    # --- ground truth ----------------------------------------------------------------

    def true_modes(self, states: np.ndarray) -> np.ndarray:
        """``states: (..., 2)`` -> ``(...) int64`` true modes."""
        states = np.asarray(states, dtype=np.float64)
        flat = states.reshape(-1, 2)
        modes = np.zeros(len(flat), dtype=np.int64)
        for k in range(len(self.shapes), 0, -1):  # reversed, so the first covering polygon wins
            modes[shapely.intersects_xy(self.shapes[k - 1], flat[:, 0], flat[:, 1])] = k
        return modes.reshape(states.shape[:-1])

    def success(self, states: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
        """``states: (N, T, 2)``, ``lengths: (N,)`` -> ``(N,) bool`` by the contract's rule."""
        return sequence_success(self.true_modes(states), self.goal_mode, lengths)

    def sample_free(self, rng: np.random.Generator, n: int, margin: float = 0.0) -> np.ndarray:
        """``(n, 2)`` uniform points in the bounds at least ``margin`` from every polygon."""
        return FreeSpaceSampler(self, margin).sample(rng, n, batch=2 * n + 16)

    def grid(self, resolution: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The evaluation grid: ``xs: (R,)``, ``ys: (R,)``, ``points: (R*R, 2)`` (row-major in y)."""
        xs = np.linspace(self.bounds[0, 0], self.bounds[0, 1], resolution)
        ys = np.linspace(self.bounds[1, 0], self.bounds[1, 1], resolution)
        gx, gy = np.meshgrid(xs, ys)
        return xs, ys, np.stack([gx.ravel(), gy.ravel()], axis=1)

    # --- file I/O ----------------------------------------------------------------------

    def to_dict(self) -> dict:
        return {"kind": "polygon-nav", "bounds": self.bounds.tolist(),
                "polygons": [p.tolist() for p in self.polygons]}

    def save(self, path: str | Path) -> None:
        write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> PolygonTask:
        return cls.from_dict(read_json(path), source=str(path))

    @classmethod
    def from_dict(cls, data, source: str | None = None) -> PolygonTask:
        def fail(message: str):
            raise InputError(message, source)

        if not isinstance(data, dict):
            fail("expected a JSON object with 'kind', 'bounds' and 'polygons'")
        for key in ("kind", "bounds", "polygons"):
            if key not in data:
                fail(f"missing field {key!r}")
        if data["kind"] != "polygon-nav":
            fail(f"field 'kind' is {data['kind']!r}; expected 'polygon-nav'")
        bounds = _as_array(data["bounds"], (2, 2), "bounds", fail)
        if not (bounds[:, 0] < bounds[:, 1]).all():
            fail("field 'bounds' must be [[xmin, xmax], [ymin, ymax]] with min < max")
        if not isinstance(data["polygons"], list) or len(data["polygons"]) < 1:
            fail("field 'polygons' must be a non-empty list of polygons")
        polygons = [_as_array(p, None, f"polygons[{i}]", fail) for i, p in enumerate(data["polygons"])]
        for i, p in enumerate(polygons):
            if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
                fail(f"field 'polygons[{i}]' must be a list of at least 3 [x, y] vertices")
        validate_polygons(polygons, fail)
        return cls(bounds, polygons)


class FreeSpaceSampler:
    """Uniform points of the bounds at least ``margin`` from every polygon; build it once
    to draw many times (the buffered union is the costly part)."""

    def __init__(self, task: PolygonTask, margin: float = 0.0):
        self.bounds = task.bounds
        union = shapely.union_all(task.shapes)
        self.region = union.buffer(margin) if margin > 0 else union
        shapely.prepare(self.region)

    def sample(self, rng: np.random.Generator, n: int, batch: int | None = None) -> np.ndarray:
        """``(n, 2)``, by rejection from rounds of ``batch`` (default ``n``) uniform draws."""
        out = np.empty((0, 2))
        while len(out) < n:
            points = rng.uniform(self.bounds[:, 0], self.bounds[:, 1], size=(batch or n, 2))
            out = np.concatenate([out, points[~shapely.intersects_xy(self.region, points[:, 0], points[:, 1])]])
        return out[:n]


def _as_array(value, shape, name, fail) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        fail(f"field {name!r} must hold numbers")
    if shape is not None and arr.shape != shape:
        fail(f"field {name!r} has shape {arr.shape}; expected {shape}")
    if not np.isfinite(arr).all():
        fail(f"field {name!r} holds NaN or inf")
    return arr


def validate_polygons(polygons: list[np.ndarray], fail) -> None:
    """Each polygon simple and convex; no two overlapping; each touching the next along an edge."""
    shapes = []
    for i, vertices in enumerate(polygons):
        ring = shapely.LinearRing(vertices)
        shape = Polygon(vertices)
        if not ring.is_simple or shape.area <= 0:
            fail(f"field 'polygons[{i}]' is self-intersecting or has zero area")
        if shape.convex_hull.area - shape.area > 1e-6 * shape.area:
            fail(f"field 'polygons[{i}]' is not convex")
        shapes.append(shape)
    for i in range(len(shapes)):
        for j in range(i + 1, len(shapes)):
            overlap = shapes[i].intersection(shapes[j]).area
            if overlap > OVERLAP_TOLERANCE * min(shapes[i].area, shapes[j].area):
                fail(f"fields 'polygons[{i}]' and 'polygons[{j}]' overlap (area {overlap:.3g})")
    for i in range(len(shapes) - 1):
        shared = shapes[i].boundary.buffer(EDGE_TOLERANCE).intersection(shapes[i + 1].boundary).length
        if shared < 10 * EDGE_TOLERANCE:
            fail(f"fields 'polygons[{i}]' and 'polygons[{i + 1}]' share no edge; consecutive polygons must be connected")


def allowed_transitions(num_modes: int) -> np.ndarray:
    """``(K, K) bool``: the contract's rule, staying, k -> k+1, k -> k-1 or polygon -> 0."""
    k = np.arange(num_modes)
    a, b = k[:, None], k[None, :]
    return (a == b) | (b == a + 1) | (b == a - 1) | (b == 0)


def sequence_success(modes: np.ndarray, goal_mode: int, lengths: np.ndarray | None = None) -> np.ndarray:
    """``modes: (N, T) int`` -> ``(N,) bool``: starts in 0, ends in ``goal_mode``, and every
    change is one that :func:`allowed_transitions` permits."""
    return plan_success(modes, allowed_transitions(goal_mode + 1), lengths)
