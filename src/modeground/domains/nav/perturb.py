"""Counterfactual perturbations of demonstration replays, labelled by a success oracle.

Two end-effector perturbations, both vectorised over replays:
- ``detour`` (the paper): pick X before Y on a demo, Z uniform in the state space, and
  replace the segment X..Y by X -> Z -> Y within the same steps.
- ``impulse`` (the authors' code): push the replay toward a random target Z with a
  Gaussian bump in time, ``s'_t = s_t + w_t (Z - s_t)``, ``w_t = a exp(-(t - t0)^2 / 2 w^2)``,
  tapered to zero at both ends so the start and final states stay as demonstrated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KINDS = ("detour", "impulse", "mixed")


def perturb_detour(demos: np.ndarray, rng: np.random.Generator, n: int, bounds: np.ndarray,
                   targets: np.ndarray | None = None) -> np.ndarray:
    """``demos: (M, T, D)`` -> ``(n, T, D)`` replays with one X-Z-Y detour each.

    The replay keeps the demo's clock: the steps between X and Y now follow X -> Z -> Y,
    equally spaced along it, so a short X..Y span with a far Z makes long jumps.  Such
    jumps test direct transitions between distant states, which is what pins the mode
    boundaries of a fully actuated system (paper Fig. 3b).  Z is uniform in ``bounds``,
    or ``targets: (n, D)`` where given (active sampling)."""
    m, t, d = demos.shape
    source = demos[rng.integers(m, size=n)]
    x = rng.integers(0, t - 2, size=n)
    y = x + 2 + (rng.random(n) * (t - 2 - x)).astype(int)  # uniform in x+2 .. T-1: a step lands inside
    z = rng.uniform(bounds[:, 0], bounds[:, 1], size=(n, d)) if targets is None else np.asarray(targets)
    rows = np.arange(n)
    start, end = source[rows, x], source[rows, y]
    first, second = np.linalg.norm(z - start, axis=1), np.linalg.norm(end - z, axis=1)
    share = first / np.maximum(first + second, 1e-12)  # where Z falls on the X-Z-Y path, in [0, 1]
    steps = np.arange(t)[None, :]
    u = np.clip((steps - x[:, None]) / (y - x)[:, None], 0.0, 1.0)  # progress X -> Y, (n, T)
    to_z = np.clip(u / np.maximum(share[:, None], 1e-12), 0.0, 1.0)[..., None]
    from_z = np.clip((u - share[:, None]) / np.maximum(1 - share[:, None], 1e-12), 0.0, 1.0)[..., None]
    path = np.where((u <= share[:, None])[..., None], start[:, None] + to_z * (z - start)[:, None],
                    z[:, None] + from_z * (end - z)[:, None])
    inside = ((steps >= x[:, None]) & (steps <= y[:, None]))[..., None]
    return np.where(inside, path, source).astype(np.float32)


@dataclass
class BoundaryProbes:
    """Where to probe a grounding: ``points: (P, D)`` on its boundaries, ``sides: (P, 2) int``
    the two modes each separates, ``demo_modes: (M, T) int`` its segmentation of the
    demonstrations and ``feasibility: (K, K)`` the spec's matrix (see :func:`perturb_probe`)."""

    points: np.ndarray
    sides: np.ndarray
    demo_modes: np.ndarray
    feasibility: np.ndarray


def probe_contexts(feasibility: np.ndarray, a: int, b: int) -> np.ndarray:
    """The modes c from which a jump to a point and back, c -> m -> c, is feasible for one
    of m = a, b and not for the other: the contexts whose outcome tells a from b."""
    round_trip = (feasibility == 0) & (feasibility.T == 0)  # (K, K): c -> m and m -> c both direct
    return np.flatnonzero(round_trip[:, a] != round_trip[:, b])


def perturb_probe(demos: np.ndarray, rng: np.random.Generator, n: int, bounds: np.ndarray,
                  probes: BoundaryProbes, jitter: float = 0.15) -> np.ndarray:
    """``demos: (M, T, D)`` -> ``(n, T, D)`` replays that jump from a demo state to a boundary
    point and straight back.  For each replay a boundary point is drawn, then a context
    mode c of :func:`probe_contexts` for its two modes, and a demo step X that the
    grounding puts in c, as it does X + 2; step X + 1 becomes the point plus Gaussian noise
    of std ``jitter``, and the rest is the demo.  Whether the replay succeeds then depends
    on which side of the boundary the point truly lies.  Points whose contexts hold no demo
    step jump from a step of one of their own modes instead, or from any step where those
    hold none either (a mode the demos cross in one step holds none)."""
    m, t, d = demos.shape
    modes = probes.demo_modes
    stays = np.zeros(modes.shape, dtype=bool)
    stays[:, : t - 2] = modes[:, : t - 2] == modes[:, 2:]
    steps = {int(c): np.argwhere(stays & (modes == c)) for c in np.unique(modes[stays])}
    pick = rng.integers(len(probes.points), size=n)
    context = probes.sides[pick, rng.integers(2, size=n)]
    pairs, inverse = np.unique(probes.sides[pick], axis=0, return_inverse=True)
    for pair, (a, b) in enumerate(pairs):
        useful = [c for c in probe_contexts(probes.feasibility, a, b) if c in steps]
        rows = np.flatnonzero(inverse.ravel() == pair)
        if useful:
            context[rows] = np.asarray(useful)[rng.integers(len(useful), size=len(rows))]
    demo, x = rng.integers(m, size=n), rng.integers(0, t - 2, size=n)  # for a mode no demo step holds
    for c in np.unique(context):
        rows = np.flatnonzero(context == c)
        if int(c) in steps:
            demo[rows], x[rows] = steps[int(c)][rng.integers(len(steps[int(c)]), size=len(rows))].T
    replays = demos[demo].copy()
    replays[np.arange(n), x + 1] = np.clip(probes.points[pick] + rng.normal(0.0, jitter, size=(n, d)),
                                           bounds[:, 0], bounds[:, 1])
    return replays.astype(np.float32)


def perturb_impulse(demos: np.ndarray, rng: np.random.Generator, n: int, bounds: np.ndarray) -> np.ndarray:
    """``demos: (M, T, D)`` -> ``(n, T, D)`` replays with one Gaussian push each."""
    m, t, d = demos.shape
    source = demos[rng.integers(m, size=n)]
    z = rng.uniform(bounds[:, 0], bounds[:, 1], size=(n, 1, d))
    centre = rng.uniform(0.1, 0.9, size=(n, 1)) * (t - 1)
    width = rng.uniform(0.03, 0.15, size=(n, 1)) * t
    strength = rng.uniform(0.3, 1.0, size=(n, 1))
    steps = np.arange(t)[None, :]
    taper = np.sqrt(np.clip(np.sin(np.pi * steps / (t - 1)), 0.0, None))  # 0 at both ends
    weight = (strength * np.exp(-0.5 * ((steps - centre) / width) ** 2) * taper)[..., None]
    return (source + weight * (z - source)).astype(np.float32)
