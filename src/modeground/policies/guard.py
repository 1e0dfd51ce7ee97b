"""The step guard of the GLiDE policies: a step toward a mode the plan does not allow next
is turned, by the classifier's reading of where it would land."""

from __future__ import annotations

import numpy as np


def forward_steps(feasibility: np.ndarray) -> np.ndarray:
    """``(K, K) bool``: from mode i, staying or a feasible move to a later mode (reversals are
    feasible too, but a policy that takes one loses progress)."""
    k = len(feasibility)
    later = np.arange(k)[None, :] > np.arange(k)[:, None]
    return np.eye(k, dtype=bool) | (later & (feasibility == 0))


def turn_order(previous: np.ndarray, notches: int) -> np.ndarray:
    """``(N, C)`` turns to try, in notches, after the previous step's ``previous: (N,)``:
    straight first when it went straight (0, +1, -1, +2, ...); otherwise one notch closer to
    straight, the same turn, then further the same way, then back through straight."""
    side = np.where(previous < 0, -1, 1)
    first = [previous - side, previous] + [previous + side * n for n in range(1, notches + 1)]
    back = [previous - side * n for n in range(2, 2 * notches + 1)]
    order = np.clip(np.stack(first + back, axis=1), -notches, notches)
    straight = [0] + [s * n for n in range(1, notches + 1) for s in (1, -1)]
    order[previous == 0] = straight + [0] * (order.shape[1] - len(straight))
    return order


def guard_steps(classifier, states: np.ndarray, steps: np.ndarray, modes: np.ndarray, predicted: np.ndarray,
                allowed: np.ndarray, turns: np.ndarray, clearance=None, keep: float = 0.0,
                turn_degrees: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """``steps: (N, 2)`` from ``states`` in ``modes``, turned until the classifier puts the
    landing state in a mode ``allowed[mode]`` permits, or in the mode it predicts here;
    with ``clearance`` (:class:`~modeground.policies.clearance.ClearanceMaps`) the landing
    state may also not be nearer than ``keep`` to another mode, nor nearer than the agent
    already is (the classifier's boundaries are off by tenths where no label pins them).
    Returns the steps (one no turn saves is dropped) and their turns in radians, which
    the next call takes as ``turns: (N,)`` so that a blocked agent follows the boundary
    instead of dithering against it."""
    d = np.radians(turn_degrees)
    order = turn_order(np.round(turns / d).astype(int), int(round(np.pi / d)))
    need = np.minimum(keep, clearance(modes, states)) - 1e-6 if clearance is not None else None
    out, chosen = np.zeros_like(steps), np.zeros(len(steps))
    pending = np.arange(len(states))
    for column in order.T:
        if not len(pending):
            break
        angle = column[pending] * d
        c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
        x, y = steps[pending, :1], steps[pending, 1:]
        turned = np.concatenate([c * x - s * y, s * x + c * y], axis=1).astype(steps.dtype)
        landing = states[pending] + turned
        landed = classifier.predict(landing)
        ok = allowed[modes[pending], landed] | (landed == predicted[pending])
        if need is not None:
            ok &= clearance(modes[pending], landing) >= need[pending]
        out[pending[ok]], chosen[pending[ok]] = turned[ok], angle[ok]
        pending = pending[~ok]
    return out, chosen
