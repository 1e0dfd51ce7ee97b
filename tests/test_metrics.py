import numpy as np
import pytest
from sklearn.metrics import balanced_accuracy_score

from modeground.metrics import balanced_accuracy


def test_balanced_accuracy_is_scikit_learns_and_scores_a_constant_guess_one_half():
    rng = np.random.default_rng(0)
    for _ in range(20):
        success, predicted = rng.random(40) < 0.3, rng.random(40) < 0.5
        assert balanced_accuracy(success, predicted) == pytest.approx(balanced_accuracy_score(success, predicted))
    success = np.array([False] * 8 + [True] * 2)
    assert balanced_accuracy(success, np.zeros(10, bool)) == 0.5  # plain accuracy: 0.8
    assert balanced_accuracy(np.ones(4, bool), np.array([True, True, False, True])) == 0.75  # failures absent
