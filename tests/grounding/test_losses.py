import numpy as np
import pytest
import torch

from modeground.grounding.losses import (LossWeights, dynamics_loss, dynamics_steps, failure_loss, init_final_loss,
                                         log_failure_loss, outcome_loss, outcome_rates, success_loss, total_loss,
                                         transition_scores)
from modeground.spec import TaskSpec

F3 = torch.tensor(TaskSpec.chain(3).feasibility_matrix())  # [[0,0,-1],[0,0,0],[0,0,0]]


def one_hot(modes, k=3):
    return torch.nn.functional.one_hot(torch.tensor(modes), k).float()[None]  # (1, N, T, K)


def test_transition_scores_hand_computed():
    beliefs = torch.tensor([[[[0.5, 0.5, 0.0], [0.0, 0.0, 1.0]]]])  # one trajectory, two steps
    mask = torch.ones(1, 2, dtype=torch.bool)
    # b1^T F b2 = 0.5 * F[0,2] + 0.5 * F[1,2] = -0.5
    assert transition_scores(beliefs, F3, mask).item() == pytest.approx(-0.5)


def test_success_and_failure_losses_hand_computed():
    beliefs = one_hot([[0, 1, 2, 2], [0, 2, 2, 2], [0, 2, 0, 2]])
    mask = torch.ones(3, 4, dtype=torch.bool)
    scores = transition_scores(beliefs, F3, mask)
    success = torch.tensor([True, True, False])
    # successes: traj 0 all feasible (0), traj 1 one jump 0->2 (-1) over 3 pairs -> mean -1/3
    assert success_loss(scores, mask, success).item() == pytest.approx((0 + 1 / 3) / 2)
    # failure: two jumps sum -2, clipped at -1
    assert failure_loss(scores, success).item() == pytest.approx(-1.0)


def test_log_failure_loss_hand_computed():
    # failure 0: E = 0.5, loss log 2; failure 1: E = 2 (two jumps), clipped to 0; the success is ignored
    scores = torch.tensor([[[-0.25, -0.25], [-1.5, -0.5], [-3.0, 0.0]]])
    success = torch.tensor([False, False, True])
    assert log_failure_loss(scores, success).item() == pytest.approx(np.log(2) / 2)
    # the belief that the last state is not final adds to E, as in failure_loss
    end_miss = torch.tensor([[0.5, 0.0, 0.0]])
    assert log_failure_loss(scores, success, end_miss).item() == pytest.approx(0.0)


def test_log_failure_loss_pulls_where_the_paper_s_vanishes():
    # a failure 0 -> 2 that a saturated grounding calls 0 -> 1: the paper's gradient on the
    # logits is ~e-12, the log loss's ~1 (its gradient is the paper's over E)
    grads = {}
    for name, loss in (("paper", failure_loss), ("log", log_failure_loss)):
        logits = torch.tensor([[[[30.0, 0, 0], [0, 30.0, 3.0]]]], requires_grad=True)
        scores = transition_scores(torch.softmax(logits, -1), F3, torch.ones(1, 2, dtype=torch.bool))
        loss(scores, torch.tensor([False])).sum().backward()
        grads[name] = logits.grad[0, 0, 1]
    assert grads["paper"].abs().max() < 1e-9
    assert grads["log"][2] < -0.9 and grads["log"][1] > 0.9  # raises belief in mode 2, lowers mode 1


def test_padding_is_ignored():
    beliefs = one_hot([[0, 1, 2, 0]])
    mask = torch.tensor([[True, True, True, False]])
    scores = transition_scores(beliefs, F3, mask)
    assert scores.sum().item() == 0  # the 2 -> 0 pair touches padding and a reversal anyway
    beliefs = one_hot([[0, 1, 0, 2]])
    assert transition_scores(beliefs, F3, mask).sum().item() == 0  # 0 -> 2 is in the padding


def test_init_final_cross_entropy():
    logits = torch.log(torch.tensor([[[[0.5, 0.25, 0.25], [0.1, 0.1, 0.8], [0.2, 0.2, 0.6]]]]))
    value = init_final_loss(torch.log_softmax(logits, -1), torch.tensor([2]))
    assert value.item() == pytest.approx(-(np.log(0.5) + np.log(0.8)))


def test_total_loss_weights_and_per_hypothesis_shape():
    logits = torch.randn(4, 5, 6, 3)
    mask = torch.ones(5, 6, dtype=torch.bool)
    success = torch.tensor([True, False, True, False, True])
    terms = total_loss(torch.log_softmax(logits, -1), F3, mask, success, torch.full((5,), 6), LossWeights(2.0, 3.0, 5.0))
    assert terms["total"].shape == (4,)
    expected = 2 * terms["succ"] + 3 * terms["fail"] + 5 * terms["init_final"]
    assert torch.allclose(terms["total"], expected)


def test_dynamics_loss_prefers_the_mode_whose_model_fits():
    # one trajectory, D = 1: the state moves +1 per step; mode 0's model predicts "keep
    # moving", mode 1's predicts "stand still"
    mask = torch.ones(1, 5, dtype=torch.bool)
    n, t = dynamics_steps(mask)
    assert n.tolist() == [0, 0, 0] and t.tolist() == [1, 2, 3]
    targets = torch.ones(3, 1)
    predicted = torch.stack([torch.ones(3, 1), torch.zeros(3, 1)], dim=-2)[None]  # (1, 3, 2, 1)
    in_mode = lambda k: torch.nn.functional.one_hot(torch.full((1, 1, 5), k), 2).float()  # (H, N, T, K)
    assert dynamics_loss(in_mode(0)[:, n, t], targets, predicted).item() == pytest.approx(0.0)
    assert dynamics_loss(in_mode(1)[:, n, t], targets, predicted).item() == pytest.approx(1.0)
    # steps whose next step is padding do not count: only step 1, in mode 1, is left
    n, t = dynamics_steps(torch.tensor([[True, True, True, False, False]]))
    assert t.tolist() == [1]
    half = torch.cat([in_mode(1)[:, :, :2], in_mode(0)[:, :, 2:]], dim=2)
    assert dynamics_loss(half[:, n, t], targets[:1], predicted[:, :1]).item() == pytest.approx(1.0)
    assert dynamics_steps(torch.tensor([[True, True, False]]))[0].numel() == 0


def test_outcome_loss_is_low_where_modes_separate_the_outcomes():
    # four releases: two in mode 1 that failed, two in mode 2 that succeeded
    success = torch.tensor([0.0, 0.0, 1.0, 1.0])
    kinds = torch.ones(4, 1)
    apart = one_hot([1, 1, 2, 2])   # (1, 4, 3): the modes split the outcomes
    mixed = one_hot([1, 2, 1, 2])   # each mode holds one success and one failure
    assert outcome_rates(apart, success, kinds)[0, 0].tolist() == pytest.approx([0.5, 0.01 / 2.02, 2.01 / 2.02])
    assert outcome_loss(apart, success, kinds).item() < 0.01
    assert outcome_loss(mixed, success, kinds).item() == pytest.approx(np.log(2), abs=1e-3)
    # the loss pulls a failure believed half in mode 2 back into mode 1
    belief = torch.tensor([[[0.0, 1.0, 0.0], [0.0, 0.5, 0.5], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]], requires_grad=True)
    outcome_loss(belief, success, kinds).backward()
    assert belief.grad[0, 1, 2] > belief.grad[0, 1, 1]


def test_outcome_loss_ignores_modes_where_a_kind_never_varies():
    # every release failed (Lift): no grounding explains them better than another, so
    # crowding them into one mode must not pay, as it would under a Beta(1, 1) prior
    success, kinds = torch.zeros(6), torch.ones(6, 1)
    spread, crowded = one_hot([0, 1, 1, 2, 2, 2]), one_hot([2, 2, 2, 2, 2, 2])
    assert outcome_loss(spread, success, kinds).item() == pytest.approx(outcome_loss(crowded, success, kinds).item(),
                                                                         abs=5e-3)
    # two kinds keep their own rates: one always fails, the other always succeeds, same modes
    both = outcome_loss(one_hot([1, 1, 1, 1]), torch.tensor([0.0, 0.0, 1.0, 1.0]),
                        torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]]))
    assert both.item() < 0.01
