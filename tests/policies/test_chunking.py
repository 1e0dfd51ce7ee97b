"""Action chunks: the training targets, the temporal ensemble, and GLiDE+BC's hand-over."""

from dataclasses import replace

import numpy as np
import pytest

from modeground.errors import InputError
from modeground.policies.action_bc import ActionBC, ActionBCConfig, AttractorSpace, ModeActionBC, action_pairs
from modeground.policies.chunking import ChunkEnsemble, action_chunks
from modeground.spec import TaskSpec
from tests.policies.test_action_bc import FAST, by_x, line_demos


def test_chunks_hold_the_next_actions_and_repeat_the_last_past_the_end():
    actions = np.arange(8.0).reshape(4, 2)
    chunks = action_chunks(actions, 3)
    assert chunks.shape == (4, 6)
    np.testing.assert_array_equal(chunks[0], [0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(chunks[3], [6, 7, 6, 7, 6, 7])
    x, y = action_pairs([np.zeros((4, 1)), np.ones((2, 1))], [actions, actions[:2]], chunk=3)
    assert x.shape == (6, 1) and y.shape == (6, 6)
    np.testing.assert_array_equal(y[5], [2, 3, 2, 3, 2, 3])  # the second demonstration's own last action


def test_the_ensemble_plays_a_true_forecast_exactly_and_averages_disagreeing_ones():
    actions = np.arange(10.0)[:, None]
    chunks = action_chunks(actions, 4)
    ensemble = ChunkEnsemble(1, 4, 1, decay=0.0)
    played = [ensemble.play(np.array([0]), chunks[t : t + 1])[0, 0] for t in range(10)]
    np.testing.assert_allclose(played, actions[:, 0])
    # a chunk that says 0 on every step, then one that says 4: the second step hears both
    both = ChunkEnsemble(1, 4, 1, decay=0.0)
    both.play(np.array([0]), np.zeros((1, 4)))
    assert both.play(np.array([0]), np.full((1, 4), 4.0))[0, 0] == pytest.approx(2.0)
    newest = ChunkEnsemble(1, 4, 1, decay=50.0)
    newest.play(np.array([0]), np.zeros((1, 4)))
    assert newest.play(np.array([0]), np.full((1, 4), 4.0))[0, 0] == pytest.approx(4.0)


def test_episodes_keep_their_own_chunks_and_clear_forgets_them():
    ensemble = ChunkEnsemble(2, 3, 1, decay=0.0)
    ensemble.play(np.array([0, 1]), np.array([[1.0] * 3, [9.0] * 3]))
    assert ensemble.play(np.array([1]), np.full((1, 3), 3.0))[0, 0] == pytest.approx(6.0)
    ensemble.clear(0)
    assert ensemble.play(np.array([0]), np.full((1, 3), 5.0))[0, 0] == pytest.approx(5.0)


def test_glide_bc_drops_the_last_modes_chunks_when_the_mode_changes():
    states, actions = line_demos()
    feasibility = TaskSpec.chain(2).feasibility_matrix()
    space = AttractorSpace(((), ()), (0.0, 0.0), (0,))
    glide = ModeActionBC(by_x, feasibility, states, actions, space, [0], replace(FAST, chunk=3))
    before, after = np.array([[0.1, 0.15]], np.float32), np.array([[0.9, 0.15]], np.float32)
    glide.reset(np.array([0]), before)
    for _ in range(2):
        assert glide.act(np.array([0]), before)[0, 1] > 0.8
    # mode 1 from this step on: its own command, not a blend with mode 0's chunks
    assert glide.act(np.array([0]), after)[0, 1] < -0.8
    bc = ActionBC(states, actions, [0], replace(FAST, chunk=3))
    assert bc.model.weights[-1].shape[-1] == 3 * actions[0].shape[1]


def test_a_chunk_below_one_is_refused():
    with pytest.raises(InputError, match="chunk"):
        ActionBCConfig(chunk=0)
