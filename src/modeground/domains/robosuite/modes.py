"""Ground-truth modes from the paper's appendix rules; used only to evaluate.

Each mode starts the first time its event happens after the previous mode began, so the
labels of a demonstration run 0, 1, ..., K-1 in order:
- Lift (3): reach until the gripper touches the cube; lift it off the table; above
  ``LIFT_HEIGHT`` (the success height) over the table.
- Can (3): reach until contact; carry to the bin; above the goal quadrant of bin 2.
- Square (4): reach until contact; carry to the peg; aligned above the peg (xy within
  ``ALIGN_RADIUS``, the success tolerance); lowered onto it (the nut's centre below the
  peg's top face while aligned; the top is read from the MuJoCo model, 13 cm over the
  table in robosuite 1.5: ``Scene.target_top``).
"""

from __future__ import annotations

import numpy as np

LIFT_HEIGHT = 0.04
ALIGN_RADIUS = 0.03


def _first(condition: np.ndarray, start: int) -> int:
    """First index >= start where ``condition`` holds, else len(condition)."""
    hits = np.flatnonzero(condition[start:])
    return start + int(hits[0]) if len(hits) else len(condition)


def event_conditions(task, scene, contact: np.ndarray, object_pos: np.ndarray) -> list[np.ndarray]:
    """The K-1 events, each ``(T,) bool``, whose first occurrences start modes 1..K-1."""
    if task.name == "lift":
        return [contact, object_pos[:, 2] - scene.table_z > LIFT_HEIGHT]
    if task.name == "can":
        xy = object_pos[:, :2]
        return [contact, ((xy > scene.goal_low) & (xy < scene.goal_high)).all(1)]
    aligned = np.linalg.norm(object_pos[:, :2] - scene.target_pos[:2], axis=1) < ALIGN_RADIUS
    return [contact, aligned, aligned & (object_pos[:, 2] < scene.target_top)]


def ground_truth_modes(task, scene, contact: np.ndarray, object_pos: np.ndarray) -> np.ndarray:
    """``contact: (T,) bool``, ``object_pos: (T, 3)`` -> ``(T,) int64`` modes."""
    modes = np.zeros(len(contact), dtype=np.int64)
    start = 0
    for k, condition in enumerate(event_conditions(task, scene, np.asarray(contact), np.asarray(object_pos)), 1):
        start = _first(condition, start)
        modes[start:] = k
    return modes


def current_modes(task, scene, contact: np.ndarray, object_pos: np.ndarray) -> np.ndarray:
    """The mode each state is in on its own, without the history :func:`ground_truth_modes`
    uses: the last of the task's events that holds there (0 where none does). A dropped
    object is back in mode 0; this is what a rollout's failure is explained by."""
    conditions = event_conditions(task, scene, np.asarray(contact), np.asarray(object_pos))
    modes = np.zeros(len(contact), dtype=np.int64)
    for k, condition in enumerate(conditions, 1):
        modes[condition] = k
    return modes
