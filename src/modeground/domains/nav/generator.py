"""Seeded random 2D navigation tasks: a chain of connected convex polygons.

Each polygon is grown outward from an edge of the previous one, so the two share that edge
exactly; a candidate is rejected when it leaves the bounds, overlaps an earlier polygon or
comes closer than ``gap`` to a non-neighbour (which would allow a mode to be skipped).
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon

from modeground.domains.nav.task import PolygonTask

BOUNDS = np.array([[-8.0, 8.0], [-8.0, 8.0]])


def generate_task(num_modes: int, seed: int, bounds: np.ndarray = BOUNDS, gap: float = 1.0,
                  max_tries: int = 2000) -> PolygonTask:
    """A task with ``num_modes - 1`` polygons (mode 0 is free space)."""
    if num_modes < 2:
        raise ValueError(f"a navigation task needs at least 2 modes, got {num_modes}")
    rng = np.random.default_rng(seed)
    area = shapely.box(bounds[0, 0] + 0.5, bounds[1, 0] + 0.5, bounds[0, 1] - 0.5, bounds[1, 1] - 0.5)
    for _ in range(max_tries):
        polygons = _grow_chain(rng, num_modes - 1, area, gap)
        if polygons is not None:
            return PolygonTask(bounds, [np.asarray(p.exterior.coords)[:-1] for p in polygons])
    raise RuntimeError(f"no {num_modes}-mode task found in {max_tries} tries (seed {seed})")


def _first_polygon(rng: np.random.Generator) -> Polygon:
    center = rng.uniform(-4.5, 4.5, size=2)
    angles = np.sort(rng.uniform(0, 2 * np.pi, size=rng.integers(4, 6)))
    radii = rng.uniform(1.8, 3.0, size=len(angles))
    points = center + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return shapely.convex_hull(shapely.MultiPoint(points)).normalize()


def _grow(rng: np.random.Generator, previous: Polygon, used_edge: tuple | None) -> Polygon | None:
    """A convex polygon on the outer side of a random edge of ``previous`` sharing that edge."""
    ring = np.asarray(shapely.orient_polygons(previous).exterior.coords)  # counter-clockwise
    edges = [(ring[i], ring[i + 1]) for i in range(len(ring) - 1)]
    edges = [e for e in edges if np.linalg.norm(e[1] - e[0]) > 2.0 and not _same_edge(e, used_edge)]
    if not edges:
        return None
    a, b = edges[rng.integers(len(edges))]
    direction = (b - a) / np.linalg.norm(b - a)
    outward = np.array([direction[1], -direction[0]])  # right of a counter-clockwise edge
    length = np.linalg.norm(b - a)
    new = [a + u * length * direction + h * outward
           for u, h in zip(rng.uniform(-0.25, 1.25, size=rng.integers(1, 3)), rng.uniform(2.2, 4.5, size=2))]
    shape = shapely.convex_hull(shapely.MultiPoint([a, b, *new]))
    return shape if _well_shaped(shape) else None  # the hull keeps a and b bit for bit, so the shared edge is exact


def _well_shaped(shape: Polygon) -> bool:
    """Large enough to cross in several steps and not a sliver."""
    return shape.area >= 5.0 and shape.area / shape.length ** 2 >= 0.035


def _same_edge(edge, other) -> bool:
    if other is None:
        return False
    return {tuple(np.round(p, 9)) for p in edge} == {tuple(np.round(p, 9)) for p in other}


def _grow_chain(rng: np.random.Generator, count: int, area, gap: float) -> list[Polygon] | None:
    chain = [_first_polygon(rng)]
    if not area.contains(chain[0]) or not _well_shaped(chain[0]):
        return None
    used_edge = None
    while len(chain) < count:
        for _ in range(50):
            candidate = _grow(rng, chain[-1], used_edge)
            if candidate is not None and _fits(candidate, chain, area, gap):
                break
        else:
            return None
        coords = np.asarray(candidate.exterior.coords)
        used_edge = _shared_edge(coords, chain[-1])
        chain.append(candidate)
    return chain


def _fits(candidate: Polygon, chain: list[Polygon], area, gap: float) -> bool:
    if not area.contains(candidate):
        return False
    if candidate.intersection(chain[-1]).area > 1e-9:
        return False
    return all(candidate.distance(p) > gap for p in chain[:-1])


def _shared_edge(coords: np.ndarray, previous: Polygon) -> tuple:
    prev = {tuple(np.round(p, 9)) for p in np.asarray(previous.exterior.coords)}
    shared = [p for p in coords[:-1] if tuple(np.round(p, 9)) in prev]
    return tuple(shared[:2])
