"""Uncertainty of a grounding: entropy and committee disagreement, and the committee trainer."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from modeground.data import TrajectorySet
from modeground.grounding.model import ClassifierConfig, ModeClassifier
from modeground.grounding.train import TrainConfig, train_classifier
from modeground.grounding.uncertainty import disagreement, predictive_entropy, uncertainty


def test_entropy_is_log_k_for_a_uniform_belief_and_zero_for_a_certain_one():
    beliefs = np.array([[[0.25, 0.25, 0.25, 0.25], [1.0, 0.0, 0.0, 0.0]]])  # (H=1, N=2, K=4)
    assert predictive_entropy(beliefs) == pytest.approx([np.log(4), 0.0], abs=1e-9)


def test_disagreement_is_the_share_of_heads_outvoted():
    votes = [0, 0, 1, 1, 1]  # five heads on one state: three vote 1
    beliefs = np.eye(3)[votes][:, None, :]  # (5, 1, 3)
    assert disagreement(beliefs) == pytest.approx([0.4])
    assert disagreement(np.eye(3)[[2, 2, 2]][:, None, :]) == pytest.approx([0.0])


def test_a_committee_disagrees_where_its_heads_do_and_one_head_never_does():
    model = ModeClassifier(ClassifierConfig(input_dim=1, num_modes=2, hidden=(), heads=2))
    with torch.no_grad():  # head 0 says mode 1 for x > 0, head 1 for x > 1
        model.weights[0][:] = torch.tensor([[[-50.0, 50.0]], [[-50.0, 50.0]]])
        model.biases[0][:] = torch.tensor([[[0.0, 0.0]], [[50.0, -50.0]]])
    states = np.array([[-1.0], [0.5], [2.0]], np.float32)
    assert uncertainty(model, states, "disagreement") == pytest.approx([0.0, 0.5, 0.0])
    single = model.keep_head(0)
    assert uncertainty(single, states, "disagreement") == pytest.approx([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="entropy or|expected one of"):
        uncertainty(model, states, "variance")


def test_a_committee_keeps_every_hypothesis_trained_to_the_end():
    rng = np.random.default_rng(0)
    states = np.sort(rng.uniform(0, 1, (40, 8, 1)).astype(np.float32), axis=1)
    data = TrajectorySet(states, rng.random(40) < 0.5, feature_names=("x",))
    feasibility = np.array([[0, 0], [-1, 0]])
    config = TrainConfig(hypotheses=3, race_epochs=1, epochs=3, warmup_epochs=1, anneal_epochs=1, batch_size=20)
    raced, _ = train_classifier(data, feasibility, config)
    committee, summary = train_classifier(data, feasibility, replace(config, committee=True))
    assert raced.config.heads == 1
    assert committee.config.heads == 3 and summary["epochs"] == 3
    assert uncertainty(committee, states[:2], "entropy").shape == (2, 8)


def test_outcome_disagreement_is_one_where_the_hypotheses_split_on_success_and_zero_where_they_agree():
    from modeground.grounding.uncertainty import outcome_disagreement

    model = ModeClassifier(ClassifierConfig(input_dim=1, num_modes=2, hidden=(), heads=2))
    with torch.no_grad():  # head 0 says mode 1 for x > 0, head 1 for x > 1
        model.weights[0][:] = torch.tensor([[[-50.0, 50.0]], [[-50.0, 50.0]]])
        model.biases[0][:] = torch.tensor([[[0.0, 0.0]], [[50.0, -50.0]]])
    feasibility = np.array([[0, 0], [-1, 0]])  # 0 -> 1 only; a success starts in 0 and ends in 1
    ends_at = np.array([2.0, 0.5, -1.0])  # both heads: success; only head 0; neither
    states = np.stack([np.linspace(-1.0, end, 6) for end in ends_at])[..., None].astype(np.float32)
    split = outcome_disagreement(model, states, np.full(3, 6), feasibility)
    assert split == pytest.approx([0.0, 1.0, 0.0])
