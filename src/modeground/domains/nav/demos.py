"""Scripted demonstrations for the 2D navigation task.

A demonstration starts at a random free-space point, goes (through at most one free-space
via point) into polygon 1, crosses each shared edge at a random point and ends at a random
interior point of the goal polygon; it is resampled by arc length to T states.  Polygons
are convex, so a straight segment between two points of one polygon stays inside it.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import LineString

from modeground.data import TrajectorySet
from modeground.domains.nav.task import PolygonTask


def scripted_demos(task: PolygonTask, n: int, seed: int, length: int = 100, max_tries: int = 200) -> TrajectorySet:
    """``n`` successful demonstrations, ``states: (n, length, 2)``."""
    rng = np.random.default_rng(seed)
    demos = []
    for _ in range(n):
        for _ in range(max_tries):
            path = resample_path(_waypoints(task, rng), length)
            if task.success(path[None])[0]:
                demos.append(path)
                break
        else:
            raise RuntimeError(f"no successful demonstration found in {max_tries} tries")
    states = np.stack(demos).astype(np.float32)
    return TrajectorySet(states, np.ones(n, dtype=bool), feature_names=("x", "y"))


def _interior_point(rng: np.random.Generator, vertices: np.ndarray, shrink: float = 0.6) -> np.ndarray:
    """A random convex combination of the vertices, pulled toward the centroid."""
    weights = rng.dirichlet(np.ones(len(vertices)))
    point = weights @ vertices
    centroid = vertices.mean(0)
    return centroid + shrink * (point - centroid)


def _edge_point(rng: np.random.Generator, first, second) -> np.ndarray:
    """A random point well inside the edge shared by two consecutive polygons."""
    shared = first.boundary.intersection(second.boundary.buffer(1e-6))
    line = shapely.line_merge(shared) if shared.geom_type != "LineString" else shared
    if line.geom_type != "LineString":
        line = max(getattr(line, "geoms", [line]), key=lambda g: g.length)
    return np.asarray(line.interpolate(rng.uniform(0.2, 0.8), normalized=True).coords[0])


def _waypoints(task: PolygonTask, rng: np.random.Generator) -> np.ndarray:
    later = shapely.union_all(task.shapes[1:]).buffer(0.2) if len(task.shapes) > 1 else None
    entry = _interior_point(rng, task.polygons[0])

    def clear(a, b) -> bool:
        return later is None or not LineString([a, b]).intersects(later)

    for _ in range(1000):
        start = task.sample_free(rng, 1, margin=0.2)[0]
        if clear(start, entry):
            points = [start]
            break
        via = task.sample_free(rng, 1, margin=0.4)[0]
        if clear(start, via) and clear(via, entry):
            points = [start, via]
            break
    else:
        raise RuntimeError("polygon 1 cannot be reached from free space without touching a later polygon")
    points.append(entry)
    for first, second in zip(task.shapes[:-1], task.shapes[1:]):
        points.append(_edge_point(rng, first, second))
    points.append(_interior_point(rng, task.polygons[-1], shrink=0.5))
    return np.asarray(points)


def resample_path(waypoints: np.ndarray, length: int) -> np.ndarray:
    """``waypoints: (W, 2)`` -> ``(length, 2)`` points equally spaced by arc length."""
    return resample_paths(waypoints[None], np.array([len(waypoints)]), length)[0]


def resample_paths(vertices: np.ndarray, counts: np.ndarray, length: int) -> np.ndarray:
    """Polylines ``vertices: (N, V, D)`` with ``counts: (N,)`` valid vertices each ->
    ``(N, length, D)`` equally spaced by arc length, both ends kept; vectorised over N."""
    n, v, _ = vertices.shape
    valid = np.arange(v)[None, :] < counts[:, None]
    last = vertices[np.arange(n), counts - 1]
    vertices = np.where(valid[..., None], vertices, last[:, None, :])  # padding = zero-length segments
    seg = np.linalg.norm(np.diff(vertices, axis=1), axis=-1)
    cum = np.concatenate([np.zeros((n, 1)), np.cumsum(seg, axis=1)], axis=1)  # (N, V)
    targets = np.linspace(0.0, 1.0, length)[None, :] * cum[:, -1:]  # (N, L)
    # One searchsorted over all rows: offset each row so rows never interleave.
    offset = (np.arange(n) * (cum[:, -1].max() + 1.0))[:, None]
    idx = np.searchsorted((cum + offset).ravel(), (targets + offset).ravel(), side="right") - 1
    idx = np.clip(idx.reshape(n, length) - np.arange(n)[:, None] * v, 0, v - 2)
    rows = np.arange(n)[:, None]
    lo, hi = cum[rows, idx], cum[rows, idx + 1]
    frac = np.where(hi > lo, (targets - lo) / np.where(hi > lo, hi - lo, 1.0), 0.0)
    a, b = vertices[rows, idx], vertices[rows, idx + 1]
    return a + frac[..., None] * (b - a)
