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
    ``predicted: (E,)``: the prediction where the plan allows the move (``feasibility == 0``);
    a move the plan forbids is taken for a misplaced boundary (``believed`` stays). After an
    external push (``pushed: (E,) bool``) the agent may be anywhere, and the classifier's
    boundaries are least reliable away from the demonstrations: the plan starts over from
    its first mode, the one reading of a state under which the policy never heads into a
    mode it may not enter."""
    trusted = feasibility[believed, predicted] == 0
    return np.where(pushed, 0, np.where(trusted, predicted, believed))


@dataclass(frozen=True)
class ModeEvent:
    """One thing the run-time monitor saw at ``step`` (0-based): ``kind`` is ``forward`` (a
    transition the plan allows), ``invalid`` (a forward skip the plan forbids: the mode is
    kept) or ``replan`` (a return to an earlier mode, held ``patience`` steps: the plan was
    asked which mode to resume, ``resumed``, and why, ``reason``)."""

    step: int
    kind: str
    believed: int
    predicted: int
    resumed: int | None = None
    reason: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


class ModeMonitor:
    """One episode's mode, from the classifier's prediction of each state filtered by the
    plan (``feasibility``, :meth:`~modeground.spec.TaskSpec.feasibility_matrix`):

    - a forward transition the plan allows is taken at once;
    - a forward skip it forbids is taken for a misplaced boundary: the mode stays;
    - a return to an earlier mode (the object dropped while carrying) that the classifier
      holds for ``patience`` steps is a setback: ``resume(believed, predicted, state)``
      (the replanner) says which mode to go on from, asked once per setback.

    Every event is kept in :attr:`events`."""

    def __init__(self, feasibility: np.ndarray, resume=None, patience: int = 3):
        self.feasibility, self.resume, self.patience = feasibility, resume, patience
        self.reset()

    def reset(self) -> None:
        self.mode, self.events, self._behind, self._answered = 0, [], 0, None
        self._skipped: int | None = None

    def update(self, step: int, predicted: int, state: np.ndarray) -> int:
        """The mode at ``step``, given the classifier's ``predicted`` mode of ``state``."""
        believed, predicted = self.mode, int(predicted)
        if predicted >= believed:
            self._behind, self._answered = 0, None
        if predicted > believed and self.feasibility[believed, predicted] == 0:
            self.mode = predicted
            self.events.append(ModeEvent(step, "forward", believed, predicted))
        elif predicted > believed:
            if self._skipped != predicted:
                self.events.append(ModeEvent(step, "invalid", believed, predicted))
            self._skipped = predicted
            return self.mode
        elif predicted < believed and self._answered != (believed, predicted):
            self._behind += 1
            if self._behind >= self.patience:
                resumed, reason = self.resume(believed, predicted, state) if self.resume else (predicted, "")
                self.events.append(ModeEvent(step, "replan", believed, predicted, resumed, reason))
                self._answered, self._behind, self.mode = (resumed, predicted), 0, resumed
        self._skipped = None
        return self.mode
