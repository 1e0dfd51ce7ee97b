"""Named features from raw poses: positions, relative poses, quaternion signs."""

from __future__ import annotations

import numpy as np
import pytest

from modeground.domains.robosuite.features import feature_matrix, pose_features, quat_multiply, yaw_quat
from modeground.domains.robosuite.tasks import TASKS


def test_pose_features_by_hand():
    half = np.sqrt(0.5)
    features = pose_features(
        TASKS["square"], object_pos=np.array([0.1, 0.2, 0.9]), object_quat=np.array([0.0, 0.0, half, half]),
        eef_pos=np.array([0.0, 0.0, 1.0]), eef_quat=np.array([-half, -half, 0.0, 0.0]),
        finger_qpos=np.array([0.03, -0.02]), target_pos=np.array([0.2, 0.1, 0.85]))
    np.testing.assert_allclose(features["nut_to_robot0_eef_pos"], [0.1, 0.2, -0.1], atol=1e-6)
    np.testing.assert_allclose(features["peg_to_robot0_eef_pos"], [0.2, 0.1, -0.15], atol=1e-6)
    # a top-down hand (half a turn about the x-y diagonal) over a nut turned a quarter about z:
    # conj(hand) * nut is half a turn about x, on the sign of the reference hand over a
    # reference nut (both x and y negative, w and z 0)
    np.testing.assert_allclose(features["nut_to_robot0_eef_quat"], [-1, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(features["gripper_state"], [0.05])
    row = feature_matrix(TASKS["square"], features)
    assert row.shape == (len(TASKS["square"].feature_names),)
    assert row[TASKS["square"].feature_names.index("gripper_state")] == pytest.approx(0.05)


def test_quaternion_signs_follow_their_reference():
    down = np.array([-0.6, -0.8, 0.0, 0.0])  # a top-down hand with its w at 0
    eef = pose_features(TASKS["lift"], np.zeros(3), np.array([0, 0, 0.6, -0.8]), np.zeros(3), down, np.zeros(2))
    np.testing.assert_allclose(eef["robot0_eef_quat"], [0.6, 0.8, 0, 0])
    np.testing.assert_allclose(eef["cube_quat"], [0, 0, -0.6, 0.8])


def test_quaternion_signs_hold_still_through_the_usual_poses():
    """A nut squared to its peg at a yaw of 180 degrees, and a top-down hand holding it,
    sway by a hundredth of a radian: neither feature may jump to the other sign."""
    features = [pose_features(TASKS["square"], np.zeros(3), yaw_quat(np.pi + sway), np.zeros(3),
                              quat_multiply(yaw_quat(np.pi / 2 + sway), np.array([1.0, 0, 0, 0])),
                              np.zeros(2), np.zeros(3)) for sway in (-0.01, 0.01)]
    for name in ("nut_quat", "nut_to_robot0_eef_quat", "robot0_eef_quat"):
        assert np.abs(features[0][name] - features[1][name]).max() < 0.02, name


def test_quat_multiply_composes_rotations():
    quarter = np.array([0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(quat_multiply(quarter, quarter), [0, 0, 1, 0], atol=1e-12)
