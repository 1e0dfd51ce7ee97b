"""Counterfactual perturbations of demonstration replays, labelled by a success oracle.

Two end-effector perturbations, both vectorised over replays:
- ``detour`` (the paper): pick X before Y on a demo, Z uniform in the state space, and
  replace the segment X..Y by X -> Z -> Y; the replay is resampled by arc length to T.
- ``impulse`` (the authors' code): push the replay toward a random target Z with a
  Gaussian bump in time, ``s'_t = s_t + w_t (Z - s_t)``, ``w_t = a exp(-(t - t0)^2 / 2 w^2)``,
  tapered to zero at both ends so the start and final states stay as demonstrated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np

from modeground.data import TrajectorySet
from modeground.envs.polygon_demos import resample_paths

Kind = Literal["detour", "impulse", "mixed"]
KINDS = ("detour", "impulse", "mixed")


def perturb_detour(demos: np.ndarray, rng: np.random.Generator, n: int, bounds: np.ndarray) -> np.ndarray:
    """``demos: (M, T, D)`` -> ``(n, T, D)`` replays with one X-Z-Y detour each."""
    m, t, d = demos.shape
    source = demos[rng.integers(m, size=n)]
    x = rng.integers(0, t - 1, size=n)
    y = np.minimum(x + 1 + rng.integers(0, t - 1, size=n) // 2, t - 1)  # Y after X, often nearby
    z = rng.uniform(bounds[:, 0], bounds[:, 1], size=(n, d))
    # Polyline vertices: demo[0..x], Z, demo[y..T-1]; at most T+1 of them.
    k = np.arange(t + 1)[None, :]
    tail_index = np.clip(y[:, None] + (k - x[:, None] - 2), 0, t - 1)
    head = np.take_along_axis(source, np.minimum(k, t - 1)[..., None].repeat(d, -1), axis=1)
    tail = np.take_along_axis(source, tail_index[..., None].repeat(d, -1), axis=1)
    vertices = np.where((k <= x[:, None])[..., None], head, tail)
    vertices[np.arange(n), x + 1] = z
    counts = x + 2 + (t - y)
    return resample_paths(vertices, counts, t).astype(np.float32)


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


PERTURBATIONS: dict[str, Callable] = {"detour": perturb_detour, "impulse": perturb_impulse}


@dataclass
class AugmentReport:
    raw_success_fraction: float
    generated: int


def augment(demos: TrajectorySet, oracle: Callable[[np.ndarray], np.ndarray], bounds: np.ndarray,
            n_success: int, n_fail: int, seed: int, kind: Kind = "detour",
            batch: int = 2000) -> tuple[TrajectorySet, AugmentReport]:
    """Perturbs demo replays in batches until ``n_success`` successes and ``n_fail``
    failures are collected; ``oracle(states: (B, T, D)) -> (B,) bool`` labels them."""
    if kind not in KINDS:
        raise ValueError(f"unknown perturbation {kind!r}; expected one of {', '.join(KINDS)}")
    rng = np.random.default_rng(seed)
    goods, bads, tried, succeeded = [], [], 0, 0
    n_good = n_bad = 0
    while n_good < n_success or n_bad < n_fail:
        if kind == "mixed":
            half = batch // 2
            states = np.concatenate([perturb_detour(demos.states, rng, half, bounds),
                                     perturb_impulse(demos.states, rng, batch - half, bounds)])
        else:
            states = PERTURBATIONS[kind](demos.states, rng, batch, bounds)
        labels = oracle(states)
        tried += len(labels)
        succeeded += int(labels.sum())
        goods.append(states[labels][: max(0, n_success - n_good)])
        bads.append(states[~labels][: max(0, n_fail - n_bad)])
        n_good += len(goods[-1])
        n_bad += len(bads[-1])
        if tried > 200 * (n_success + n_fail) + 10 * batch:
            raise RuntimeError(f"after {tried} perturbations only {n_good} successes and {n_bad} failures")
    states = np.concatenate(goods + bads)
    success = np.concatenate([np.ones(n_good, bool), np.zeros(n_bad, bool)])
    order = rng.permutation(len(states))
    data = TrajectorySet(states[order], success[order], feature_names=demos.feature_names)
    return data, AugmentReport(raw_success_fraction=succeeded / tried, generated=tried)
