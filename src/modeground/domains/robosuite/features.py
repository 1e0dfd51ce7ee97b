"""Named features from raw poses, in one frame: the MuJoCo world frame.

Quaternions are ``(x, y, z, w)`` as robosuite writes them. q and -q are one rotation and a
classifier should see one, so each quaternion's sign is chosen on the hemisphere of a
reference, and the sign flips only at rotations half a turn from it. Each reference is
placed so that the usual poses lie far from that flip:
- the end effector: the gripper pointing down at the arm's resting yaw
  (``EEF_REFERENCE``, whose w is 0), so that a top-down hand never flips sign;
- objects: a turn of 45 degrees about z (``OBJECT_REFERENCE``). Objects on the table turn
  about z alone, and ``w >= 0`` would flip at a yaw of 180 degrees, where a nut squared
  to its peg often comes to rest: on most Square demonstrations ``nut_quat`` jumped
  between ``(0, 0, 1, 0)`` and ``(0, 0, -1, 0)`` from step to step. This reference puts
  the flip 45 degrees from each yaw of an object squared to the world axes;
- an object relative to the end effector: that of the reference object in the reference
  hand (``RELATIVE_REFERENCE``). A top-down hand over an upright object is half a turn
  from it about a horizontal axis, w = 0, so ``w >= 0`` flipped its sign at random.

- ``<obj>_pos``, ``<obj>_quat``: the object's world pose.
- ``<obj>_to_robot0_eef_pos``: object position minus end-effector position, world axes.
  (robosuite's own ``*_to_robot0_eef_pos`` observations use the end-effector's rotating
  frame instead; a world-frame offset keeps "holding it" a constant.)
- ``<obj>_to_robot0_eef_quat``: the object's orientation relative to the end effector,
  ``conj(q_eef) * q_obj``.
- ``robot0_eef_pos``, ``robot0_eef_quat``: the pose of the end-effector *site* (the
  frame the OSC controller moves; robosuite 1.5's ``robot0_eef_quat`` observation reads
  the hand body instead, see robosuite issue 298).
- ``gripper_state``: finger opening in metres (left minus right finger joint), ~0.08 open.
"""

from __future__ import annotations

import numpy as np


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of ``(..., 4)`` xyzw quaternions."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def yaw_quat(yaw: float) -> np.ndarray:
    """The turn by ``yaw`` radians about z."""
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


EEF_REFERENCE = np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0])
OBJECT_REFERENCE = yaw_quat(np.pi / 4)
RELATIVE_REFERENCE = quat_multiply(quat_conjugate(EEF_REFERENCE), OBJECT_REFERENCE)


def canonical_quat(q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``q`` or ``-q``, whichever lies on ``reference``'s hemisphere."""
    return np.where((q * reference).sum(-1, keepdims=True) < 0, -q, q)


def sign_quaternions(task, features: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``features`` (name -> ``(..., width)``) with each quaternion of ``task`` on its
    reference's hemisphere; the sign is chosen in float64 whatever the input's dtype."""
    o = task.object
    references = {f"{o}_quat": OBJECT_REFERENCE, f"{o}_to_robot0_eef_quat": RELATIVE_REFERENCE,
                  "robot0_eef_quat": EEF_REFERENCE}
    return {name: canonical_quat(np.asarray(value, np.float64), references[name]) if name in references else value
            for name, value in features.items()}


def pose_features(task, object_pos, object_quat, eef_pos, eef_quat, finger_qpos, target_pos=None) -> dict[str, np.ndarray]:
    """Every feature of ``task`` from raw poses with a common leading shape ``(...)``:
    ``object_pos (..., 3)``, ``object_quat (..., 4)``, ``eef_pos (..., 3)``, ``eef_quat (..., 4)``,
    ``finger_qpos (..., 2)``, ``target_pos (..., 3)`` (Square's peg). Returns ``name -> (..., width)``."""
    o = task.object
    out = {
        f"{o}_pos": object_pos,
        f"{o}_quat": object_quat,
        f"{o}_to_robot0_eef_pos": object_pos - eef_pos,
        f"{o}_to_robot0_eef_quat": quat_multiply(quat_conjugate(eef_quat), object_quat),
    }
    if task.target:
        out[f"{task.target}_pos"] = target_pos
        out[f"{task.target}_to_robot0_eef_pos"] = target_pos - eef_pos
    out["robot0_eef_pos"] = eef_pos
    out["robot0_eef_quat"] = eef_quat
    out["gripper_state"] = (finger_qpos[..., 0] - finger_qpos[..., 1])[..., None]
    return {k: np.asarray(v, dtype=np.float32) for k, v in sign_quaternions(task, out).items()}


def feature_matrix(task, features: dict[str, np.ndarray]) -> np.ndarray:
    """``(..., D) float32`` columns in ``task.feature_names`` order."""
    return np.concatenate([features[name] for name, _ in task.features], axis=-1).astype(np.float32)
