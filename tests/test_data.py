import numpy as np
import pytest

from modeground.data import TrajectorySet
from modeground.errors import InputError


def _save(tmp_path, **arrays):
    path = tmp_path / "data.npz"
    np.savez(path, **arrays)
    return path


def test_round_trip(tmp_path):
    data = TrajectorySet(np.random.rand(4, 10, 2).astype(np.float32), np.array([1, 0, 1, 0], bool),
                         np.array([10, 5, 7, 10]), ("x", "y"))
    data.save(tmp_path / "d.npz")
    back = TrajectorySet.load(tmp_path / "d.npz")
    assert np.array_equal(back.states, data.states) and back.lengths.tolist() == [10, 5, 7, 10]
    assert back.feature_names == ("x", "y") and back.mask.sum() == 32


def test_perturbations_survive_saving_subsets_selection_and_joins(tmp_path):
    data = TrajectorySet(np.random.rand(3, 6, 2).astype(np.float32), np.array([1, 0, 1], bool), np.array([6, 4, 6]),
                         ("x", "y"), ("", "gripper release", "gripper release"), np.array([[0, 0], [1, 4], [2, 5]]))
    data.save(tmp_path / "d.npz")
    back = TrajectorySet.load(tmp_path / "d.npz")
    assert back.perturbations == data.perturbations and back.perturbed_steps.tolist() == [[0, 0], [1, 4], [2, 5]]
    part = back.subset(back.success).select_features(["y"])
    assert part.perturbations == ("", "gripper release") and part.perturbed_steps.tolist() == [[0, 0], [2, 5]]
    joined = TrajectorySet.concatenate([part, TrajectorySet(part.states, part.success, part.lengths, ("y",))])
    assert joined.perturbations == ("", "gripper release", "", "") and len(joined.perturbed_steps) == 4
    assert not TrajectorySet(data.states, data.success).has_perturbations
    with pytest.raises(ValueError, match="starting inside its trajectory"):
        TrajectorySet(data.states, data.success, data.lengths, perturbations=("", "a", ""),
                      perturbed_steps=np.array([[0, 0], [4, 5], [0, 0]]))


good = dict(states=np.zeros((3, 5, 2), np.float32), success=np.array([True, False, True]))


@pytest.mark.parametrize("arrays, message", [
    (dict(success=good["success"]), "missing array 'states'"),
    (dict(states=good["states"]), "missing array 'success'"),
    (dict(states=np.zeros((3, 5)), success=good["success"]), "expected a numeric \\(N, T, D\\)"),
    (dict(states=good["states"], success=np.array([True, False])), "expected \\(3,\\)"),
    (dict(states=np.full((3, 5, 2), np.nan), success=good["success"]), "NaN or inf"),
    (dict(states=good["states"], success=good["success"], lengths=np.array([5, 9, 5])), "'lengths' must lie"),
    (dict(good, perturbations=np.array(["", "a", ""])), "come together"),
    (dict(good, perturbations=np.array(["", "a"]), perturbed_steps=np.zeros((2, 2), int)), "expected \\(3,\\) strings"),
    (dict(good, perturbations=np.array(["", "a", ""]), perturbed_steps=np.zeros((3, 3), int)), "expected \\(3, 2\\)"),
    (dict(good, perturbations=np.array(["", "a", ""]), perturbed_steps=np.array([[0, 0], [3, 6], [0, 0]])),
     "outside 0 <= start <= stop <= length"),
    (dict(good, perturbations=np.array(["", "a", ""]), perturbed_steps=np.array([[0, 0], [5, 5], [0, 0]])),
     "starts past its trajectory's end"),
])
def test_bad_trajectory_files(tmp_path, arrays, message):
    path = _save(tmp_path, **arrays)
    with pytest.raises(InputError, match=message) as err:
        TrajectorySet.load(path)
    assert str(path) in str(err.value)


def test_single_class_rejected_for_training(tmp_path):
    path = _save(tmp_path, states=good["states"], success=np.ones(3, bool))
    TrajectorySet.load(path)
    with pytest.raises(InputError, match="every trajectory successful"):
        TrajectorySet.load(path, require_both_labels=True)


def test_nan_in_padding_is_allowed(tmp_path):
    states = np.zeros((2, 5, 2), np.float32)
    states[0, 4] = np.nan
    path = _save(tmp_path, states=states, success=np.array([True, False]), lengths=np.array([4, 5]))
    assert TrajectorySet.load(path).lengths.tolist() == [4, 5]


def test_select_features_by_name_and_vector_prefix():
    names = ("can_pos[0]", "can_pos[1]", "can_pos[2]", "gripper_state")
    states = np.arange(2 * 3 * 4, dtype=np.float32).reshape(2, 3, 4)
    data = TrajectorySet(states, np.array([True, False]), feature_names=names)
    picked = data.select_features(["gripper_state", "can_pos"])
    assert picked.feature_names == ("gripper_state", "can_pos[0]", "can_pos[1]", "can_pos[2]")
    np.testing.assert_array_equal(picked.states, states[..., [3, 0, 1, 2]])
    with pytest.raises(InputError, match="selects the feature 'can_quat'"):
        data.select_features(["can_quat"])
    unnamed = TrajectorySet(states, np.array([True, False]))
    assert unnamed.select_features(["x", "y"]) is unnamed


def test_state_changes_see_through_a_quaternion_sign_flip():
    turn = np.array([[0, 0, np.sin(a / 2), np.cos(a / 2)] for a in (2.9, 3.0, 3.1)])
    turn[2] *= -1  # the third state's sign chosen the other way: the same rotation as +turn[2]
    position = np.array([[0.0], [0.5], [1.5]])
    states = np.concatenate([position, turn, position], axis=1)[None].astype(np.float32)
    names = ("x", "nut_quat[0]", "nut_quat[1]", "nut_quat[2]", "nut_quat[3]", "y")
    changes = TrajectorySet(states, np.array([True]), feature_names=names).state_changes()
    assert changes.shape == (1, 2, 6)
    np.testing.assert_allclose(changes[0, :, [0, 5]], [[0.5, 1.0], [0.5, 1.0]])
    assert np.abs(changes[0, :, 1:5]).max() < 0.06  # a tenth of a radian each step, not a jump of 2
    np.testing.assert_allclose(changes[0, 1, 1:5], -turn[2] - turn[1], atol=1e-6)
    unnamed = TrajectorySet(states, np.array([True])).state_changes()  # x0.. x5: no quaternion known
    assert np.abs(unnamed[0, 1, 1:5]).max() > 1.9
