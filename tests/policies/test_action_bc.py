"""BC on commands and GLiDE+BC: per-mode data with margins, attractors, the monitor's mode."""

from dataclasses import replace

import numpy as np
import pytest

from modeground.errors import InputError
from modeground.metrics import wilson_interval
from modeground.policies.action_bc import (
    ActionBC,
    ActionBCConfig,
    AttractorSpace,
    ModeActionBC,
    mode_attractors,
    near_modes,
)
from modeground.policies.bc import BCConfig, fit_regressors
from modeground.spec import TaskSpec

FAST = ActionBCConfig(bc=BCConfig(hidden=(32, 32), epochs=150, lr=3e-3, batch_size=64), margin=1)


def line_demos(count=4, steps=20):
    """States ``(x, y)`` walking right along x in [0, 1]; the action is +1 in mode 0 (x < 0.5)
    and -1 in mode 1 on its second column, so one regressor per mode is what fits."""
    states, actions = [], []
    for d in range(count):
        x = np.linspace(0, 1, steps)
        s = np.stack([x, np.full(steps, 0.1 * d)], 1).astype(np.float32)
        a = np.stack([np.ones(steps), np.where(x < 0.5, 1.0, -1.0)], 1).astype(np.float32)
        states.append(s), actions.append(a)
    return states, actions


def by_x(states):
    return (np.asarray(states)[..., 0] >= 0.5).astype(np.int64)


def test_near_modes_widens_each_mode_by_the_margin():
    near = near_modes(np.array([0, 0, 0, 1, 1, 1]), 2, 1)
    np.testing.assert_array_equal(near[:, 0], [1, 1, 1, 1, 0, 0])
    np.testing.assert_array_equal(near[:, 1], [0, 0, 1, 1, 1, 1])


def test_mode_attractors_are_the_mean_last_state_before_the_change_and_the_final_state():
    states = [np.array([[0.0], [1.0], [2.0], [3.0]]), np.array([[0.0], [3.0], [5.0], [7.0]])]
    modes = [np.array([0, 0, 1, 1]), np.array([0, 1, 1, 1])]
    a0, a1 = mode_attractors(states, modes, AttractorSpace(((0,), (0,)), (1.0, 1.0), (0,)))
    assert a0 == pytest.approx([0.5])   # (1 + 0) / 2: the last states of mode 0
    assert a1 == pytest.approx([5.0])   # (3 + 7) / 2: the final states
    none = mode_attractors(states, modes, AttractorSpace(((), (0,)), (0.0, 1.0), (0,)))
    assert none[0] is None


@pytest.mark.parametrize("conditioning", ["split", "input"])
def test_glide_bc_acts_with_each_episodes_mode_and_bc_within_the_command_range(conditioning):
    states, actions = line_demos()
    feasibility = TaskSpec.chain(2).feasibility_matrix()
    space = AttractorSpace(((), ()), (0.0, 0.0), (0,))
    glide = ModeActionBC(by_x, feasibility, states, actions, space, [0], replace(FAST, conditioning=conditioning))
    bc = ActionBC(states, actions, [0], FAST)
    probe = np.array([[0.2, 0.15], [0.8, 0.15]], np.float32)
    glide.reset(np.array([0, 0]), probe)
    # episode 0 sees mode 0, episode 1 is told mode 1 (a forward move the plan allows)
    acted = glide.act(np.array([0, 1]), probe)
    assert acted[0, 1] > 0.8 and acted[1, 1] < -0.8
    assert [glide.mode(0), glide.mode(1)] == [0, 1]
    bc.reset(np.array([0]), probe[:1])
    assert np.abs(bc.act(np.array([0]), probe[:1])).max() <= 1.0


def test_input_conditioning_is_one_network_that_reads_the_mode():
    states, actions = line_demos()
    feasibility = TaskSpec.chain(2).feasibility_matrix()
    space = AttractorSpace(((), ()), (0.0, 0.0), (0,))
    glide = ModeActionBC(by_x, feasibility, states, actions, space, [0, 1], replace(FAST, conditioning="input"))
    assert glide.model.weights[0].shape[0] == 2  # one regressor per training seed, not per (seed, mode)
    at_boundary = np.array([[0.5, 0.15], [0.5, 0.15]], np.float32)
    np.testing.assert_array_equal(glide.with_mode(at_boundary, np.array([0, 1]))[:, 2:], [[1, 0], [0, 1]])
    told = glide.model.predict(glide.with_mode(at_boundary, np.array([0, 1])), np.zeros(2, int))
    assert told[0, 1] > 0.5 and told[1, 1] < -0.5  # the same state, the mode's own command


def test_an_unknown_conditioning_is_refused():
    with pytest.raises(InputError, match="conditioning"):
        ActionBCConfig(conditioning="mixture")


def test_the_attractor_nudges_the_position_command_toward_the_modes_point():
    states, actions = line_demos()
    feasibility = TaskSpec.chain(2).feasibility_matrix()
    space = AttractorSpace(((0,), (0,)), (1.0, 1.0), (0,))
    glide = ModeActionBC(by_x, feasibility, states, actions, space, [0], FAST)
    state = np.array([0.0, 0.0])
    push = glide.attractor_push(state, 0)
    # down the gradient of exp(|x - a|): x below the attractor is pushed up, by 0.1 exp(d)
    d = abs(0.0 - glide.attractors[0][0])
    assert -push[0] == pytest.approx(0.1 * np.exp(d))
    flipped = ModeActionBC(by_x, feasibility, states, actions, AttractorSpace(((0,), (0,)), (-1.0, -1.0), (0,)),
                           [0], FAST)
    assert flipped.attractor_push(state, 0)[0] == pytest.approx(-push[0])


def test_shared_inputs_give_every_regressor_the_same_normalisation():
    rng = np.random.default_rng(0)
    wide, narrow = rng.normal(0, 1, (50, 2)), rng.normal(0, 0.001, (50, 2))
    y = np.zeros((50, 1))
    own = fit_regressors([wide, narrow], [y, y], BCConfig(epochs=1))
    shared = fit_regressors([wide, narrow], [y, y], BCConfig(epochs=1), shared_inputs=np.concatenate([wide, narrow]))
    assert own.x_scale[1].min() < 0.01
    assert shared.x_scale[0].tolist() == shared.x_scale[1].tolist()


def test_minibatches_fit_as_full_batches_do():
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, (400, 2)).astype(np.float32)
    y = (x[:, :1] * 2 - x[:, 1:]).astype(np.float32)
    model = fit_regressors([x], [y], BCConfig(hidden=(32,), epochs=60, lr=1e-2, batch_size=50))
    error = np.abs(model.predict(x, np.zeros(len(x), int)) - y).mean()
    assert error < 0.05


def test_wilson_interval():
    low, high = wilson_interval(5, 10)
    assert (round(low, 4), round(high, 4)) == (0.2366, 0.7634)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(50, 50)[1] == pytest.approx(1.0) and wilson_interval(50, 50)[0] == pytest.approx(0.9287, abs=1e-4)
