"""Ground-truth modes from the simulator, in the style of the paper's appendix; used only to evaluate.

Each mode starts the first time its event happens after the previous mode began, so the
modes of a demonstration run 0, 1, ..., K-1 in order. The events (:func:`events`, read
from the simulator at every step):

- pick-place-v3 (3): reach until both gripper pads touch the puck; carry it; at the
  goal: the puck within ``GOAL_RADIUS`` of the goal (Meta-World's success radius, 7 cm).
- assembly-v3 (4): reach until both pads touch the nut; carry; aligned: the
  nut's centre within ``ALIGN_RADIUS`` of the peg's axis (2 cm: Meta-World's success
  tolerance); lowered: aligned, with the nut's centre below the peg's top (the success).
- hammer-v3 (3): reach until both pads touch the hammer; carry it to the nail; drive:
  the hammer touches the nail.

"Touch" is a contact between collision geoms of the two bodies. (Meta-World's named
geoms of the nut and the hammer, ``WrenchHandle``, ``HammerHead``, are visual and never
collide, so its ``touching_main_object`` never holds on these two tasks.)
"""

from __future__ import annotations

import numpy as np

GOAL_RADIUS = 0.07
ALIGN_RADIUS = 0.02


def events(env, task) -> np.ndarray:
    """``(K-1,) bool``: whether each of ``task``'s events holds in the Meta-World ``env`` now."""
    touching = _touching(env, "leftpad", task.grasped) and _touching(env, "rightpad", task.grasped)
    if task.name == "pick-place-v3":
        return np.array([touching, np.linalg.norm(env._get_pos_objects() - env._target_pos) <= GOAL_RADIUS])
    if task.name == "assembly-v3":
        error = env._target_pos - env._get_site_pos("RoundNut")
        aligned = np.linalg.norm(error[:2]) < ALIGN_RADIUS
        return np.array([touching, aligned, aligned and error[2] > 0.0])
    return np.array([touching, _touching(env, "hammer", "nail_link")])


def _touching(env, body_a: str, body_b: str) -> bool:
    """Whether a geom of body ``body_a`` is in contact with one of body ``body_b``."""
    a, b = env.model.body(body_a).id, env.model.body(body_b).id
    owners = env.model.geom_bodyid
    return any({owners[c.geom1], owners[c.geom2]} == {a, b} for c in env.data.contact[:env.data.ncon])


def modes_from_events(events: np.ndarray) -> np.ndarray:
    """``events: (T, K-1) bool`` -> ``(T,) int64`` modes."""
    modes = np.zeros(len(events), dtype=np.int64)
    start = 0
    for k in range(events.shape[1]):
        hits = np.flatnonzero(events[start:, k])
        start = start + int(hits[0]) if len(hits) else len(events)
        modes[start:] = k + 1
    return modes
