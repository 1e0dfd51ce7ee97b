"""Run-time monitoring: which transition made an episode fail, when, where, and what the
grounding classifier saw there."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Failure:
    """``true_from -> true_to``: the invalid transition; ``step``: the step that made it
    (1-based); ``predicted_*``: the classifier's modes just before and after (None without one);
    ``timeout``: no invalid transition, the goal was simply not reached."""

    episode: int
    step: int
    true_from: int
    true_to: int
    position: tuple[float, float]
    predicted_from: int | None = None
    predicted_to: int | None = None
    timeout: bool = False
    seed: int = 0  # which trained policy (training seed index) ran the episode

    @property
    def _episode(self) -> str:
        return f"episode {self.episode}" + (f" (policy seed {self.seed})" if self.seed else "")

    def text(self, mode_names: list[str], feasibility: np.ndarray | None = None) -> str:
        x, y = self.position
        if self.timeout:
            return (f"{self._episode}: did not reach the goal in {self.step} steps; it was last in "
                    f"{mode_names[self.true_to]} at ({x:.2f}, {y:.2f})")
        text = (f"{self._episode}: invalid transition {mode_names[self.true_from]} -> "
                f"{mode_names[self.true_to]} at step {self.step}, at ({x:.2f}, {y:.2f})")
        if self.predicted_from is not None:
            text += f"; the classifier saw {mode_names[self.predicted_from]} -> {mode_names[self.predicted_to]}"
            if feasibility is not None:
                skipped = -int(feasibility[self.predicted_from, self.predicted_to])
                text += (f", which the plan forbids (skips {skipped} mode{'s' if skipped != 1 else ''})" if skipped > 0
                         else ", which the plan allows: the classifier misplaced the boundary here")
        return text

    def to_dict(self, mode_names: list[str], feasibility: np.ndarray | None = None) -> dict:
        return {**asdict(self), "position": list(self.position), "text": self.text(mode_names, feasibility)}


def track_modes(believed: np.ndarray, predicted: np.ndarray, pushed: np.ndarray, feasibility: np.ndarray) -> np.ndarray:
    """The mode each episode is in now, from ``believed: (E,)`` and the classifier's
    ``predicted: (E,)``: the prediction where the plan allows the move (``feasibility == 0``).
    A move the plan forbids is taken for a misplaced boundary (``believed`` stays), unless an
    external push moved the agent (``pushed: (E,) bool``): then the agent has lost track and
    starts the plan over from its first mode, the safe reading of any state."""
    feasible = feasibility[believed, predicted] == 0
    return np.where(feasible, predicted, np.where(pushed, 0, believed))


def forward_steps(feasibility: np.ndarray) -> np.ndarray:
    """``(K, K) bool``: from mode i, staying or a feasible move to a later mode (reversals are
    feasible too, but a policy that takes one loses progress)."""
    k = len(feasibility)
    later = np.arange(k)[None, :] > np.arange(k)[:, None]
    return np.eye(k, dtype=bool) | (later & (feasibility == 0))


def guard_steps(classifier, states: np.ndarray, steps: np.ndarray, modes: np.ndarray, predicted: np.ndarray,
                allowed: np.ndarray, turns: np.ndarray, turn_degrees: float = 20.0,
                lookahead: int = 1, clearance=None, keep: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``steps: (N, 2)`` from ``states`` in ``modes``, turned until the classifier puts the
    states 1..``lookahead`` steps ahead in modes ``allowed[mode]`` permits, or in the mode
    predicted here (looking further than one step keeps a margin from boundaries the
    classifier misplaces). With ``clearance`` (a :class:`~modeground.policies.clearance.ClearanceMaps`)
    a step also may not end nearer than ``keep`` to such a mode, nor nearer than it already is.
    Returns the steps (a step no turn saves is dropped) and their turns in radians.

    ``turns: (N,)`` are the previous step's: the search starts one notch closer to straight
    than that, then keeps the same sense, so an agent blocked by a mode it may not enter
    follows its boundary instead of dithering against it."""
    d = np.radians(turn_degrees)
    notches = int(round(np.pi / d))
    previous = np.round(turns / d).astype(int)
    side = np.where(previous < 0, -1, 1)
    first = [previous - side, previous] + [previous + side * n for n in range(1, notches + 1)]
    back = [previous - side * n for n in range(2, 2 * notches + 1)]
    order = np.clip(np.stack(first + back, axis=1), -notches, notches)  # (N, C) in notches
    order[previous == 0] = np.array([0] + [s * n for n in range(1, notches + 1) for s in (1, -1)]
                                    + [0] * (order.shape[1] - 2 * notches - 1))
    out, chosen = np.zeros_like(steps), np.zeros(len(steps))
    pending = np.arange(len(states))
    ahead = np.arange(1, lookahead + 1, dtype=steps.dtype)[None, :, None]
    if clearance is not None:
        need = np.minimum(keep, clearance(modes, states)) - 1e-6
    for column in order.T:
        if not len(pending):
            break
        angle = column[pending] * d
        c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
        x, y = steps[pending, :1], steps[pending, 1:]
        turned = np.concatenate([c * x - s * y, s * x + c * y], axis=1).astype(steps.dtype)
        landed = classifier.predict(states[pending, None] + ahead * turned[:, None])  # (P, lookahead)
        ok = (allowed[modes[pending, None], landed] | (landed == predicted[pending, None])).all(-1)
        if clearance is not None:
            ok &= clearance(modes[pending], states[pending] + turned) >= need[pending]
        out[pending[ok]], chosen[pending[ok]] = turned[ok], angle[ok]
        pending = pending[~ok]
    return out, chosen


def first_invalid_transition(modes: np.ndarray, allowed: np.ndarray) -> int | None:
    """``modes: (T,)`` true modes -> the index t of the first state entered by a transition
    ``modes[t-1] -> modes[t]`` that ``allowed: (K, K) bool`` forbids, or None."""
    bad = np.flatnonzero(~allowed[modes[:-1], modes[1:]])
    return int(bad[0]) + 1 if len(bad) else None


def explain_trajectory(states: np.ndarray, true_modes: np.ndarray, allowed: np.ndarray, episode: int = 0,
                       predicted: np.ndarray | None = None) -> Failure | None:
    """The failure of a recorded trajectory ``states: (T, 2)`` with ``true_modes: (T,)``;
    None if it makes no invalid transition."""
    t = first_invalid_transition(true_modes, allowed)
    if t is None:
        return None
    before, after = (None, None) if predicted is None else (int(predicted[t - 1]), int(predicted[t]))
    return Failure(episode, t, int(true_modes[t - 1]), int(true_modes[t]), tuple(map(float, states[t])),
                   before, after)
