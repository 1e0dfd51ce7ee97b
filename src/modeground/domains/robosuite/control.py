"""Pose targets to OSC actions: the one controller scripted demos and replays share.

The default Panda controller takes delta actions in [-1, 1] scaled to 0.05 m and 0.5 rad
per step in the robot's base frame, whose axes are the world's in these tasks.
"""

from __future__ import annotations

import numpy as np

POS_SCALE = 0.05
ROT_SCALE = 0.5
OPEN, CLOSED = -1.0, 1.0


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """``(4,)`` xyzw -> ``(3, 3)``."""
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def rotation_vector(m: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a ``(3, 3)`` rotation."""
    angle = np.arccos(np.clip((np.trace(m) - 1) / 2, -1.0, 1.0))
    if angle < 1e-6:
        return np.zeros(3)
    axis = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    if np.pi - angle < 1e-3:  # near a half turn the antisymmetric part vanishes
        axis = np.sqrt(np.clip((np.diag(m) + 1) / 2, 0, None)) * np.sign(axis + 1e-12)
        return axis / np.linalg.norm(axis) * angle
    return axis / (2 * np.sin(angle)) * angle


def top_down(yaw: float) -> np.ndarray:
    """``(3, 3)``: the gripper pointing down, fingers closing across the world axis at ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def pose_action(eef_pos: np.ndarray, eef_rot: np.ndarray, target_pos: np.ndarray, target_rot: np.ndarray,
                gripper: float, speed: float = 0.6, gain: float = 1.0) -> np.ndarray:
    """``(7,)`` action moving toward the target pose: translation at most ``speed`` x 0.05 m
    per step, rotation along the shortest arc, gripper command -1 (open) .. 1 (closed)."""
    move = gain * (np.asarray(target_pos) - eef_pos) / POS_SCALE
    norm = np.linalg.norm(move)
    if norm > speed:
        move *= speed / norm
    turn = np.clip(rotation_vector(target_rot @ eef_rot.T) / ROT_SCALE, -1.0, 1.0)
    return np.concatenate([move, turn, [gripper]])
