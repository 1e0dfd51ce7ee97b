import json
import time
from dataclasses import replace

import numpy as np
import pytest
import torch

from modeground.domains.nav.evaluation import mode_miou
from modeground.metrics import label_accuracy, mode_overlap, predicted_success, segment_boundaries
from modeground.grounding.model import ClassifierConfig, DynamicsModel, ModeClassifier
from modeground.grounding.losses import LossWeights, initial_mode_prior
from modeground.grounding.train import (TrainConfig, Trainer, distinct_rows, learning_rate, loss_weights,
                                       train_classifier)


def test_checkpoint_round_trip(tmp_path):
    model = ModeClassifier(ClassifierConfig(2, 4, (16, 8), heads=3, feature_names=("x", "y")), seed=1)
    model.set_normalization(np.random.rand(50, 2) * 5)
    model.save(tmp_path)
    loaded = ModeClassifier.load(tmp_path)
    x = torch.randn(7, 2)
    assert loaded.config == model.config
    assert torch.equal(loaded(x), model(x))
    single = model.keep_head(2)
    assert torch.equal(single(x)[0], model(x)[2])


def test_dynamics_model_learns_a_spring_through_its_state_term():
    # a damped spring toward x = 3, d_{t+1} = 0.9 d_t - 0.2 (x_t - 3) with d_t = x_t - x_{t-1}:
    # the next change depends on where the state is, which no map from d_t alone can express
    x, d = [0.0], [0.0]
    for _ in range(40):
        d.append(0.9 * d[-1] - 0.2 * (x[-1] - 3.0))
        x.append(x[-1] + d[-1])
    x, d = torch.tensor(x)[:, None], torch.tensor(d)[:, None]
    psi = DynamicsModel(heads=2, num_modes=1, dim=1)
    optimizer = torch.optim.Adam(psi.parameters(), lr=0.05)
    for _ in range(1500):
        optimizer.zero_grad()
        predicted = psi(d[None, :-1], x[None, :-1])  # (H, 1, 40, 1, 1): d_{t+1} from d_t and x_t
        ((predicted[:, 0, :, 0] - d[None, 1:]) ** 2).mean().backward()
        optimizer.step()
    with torch.no_grad():
        predicted = psi(d[None, :-1], x[None, :-1])
        single = psi.keep_head(1)
        assert torch.equal(single(d[None, :-1], x[None, :-1])[0], predicted[1])
    error = (predicted[:, 0, :, 0] - d[None, 1:]).abs().max().item()
    # the best affine map from d_t alone (least squares) misses by far more
    inputs = torch.cat([d[:-1], torch.ones_like(d[:-1])], dim=1)
    best = torch.linalg.lstsq(inputs, d[1:]).solution
    assert error < 0.01 < (inputs @ best - d[1:]).abs().max().item()
    fixed_point = -single.bias.item() / single.state_weight.item()
    assert fixed_point == pytest.approx(3.0, abs=0.05)


def test_training_dynamics_loss_pairs_each_change_with_the_next_and_skips_padding():
    # s_t = t^2 accelerates, so psi = "keep moving as before" misses by s_{t+1} - 2 s_t + s_{t-1};
    # the second trajectory stops at 5 steps and is padded with its last state
    from modeground.data import TrajectorySet
    from modeground.grounding.train import _Batchable

    squares = (np.arange(8, dtype=np.float32) ** 2)[:, None]
    states = np.stack([squares, np.where(np.arange(8)[:, None] < 5, squares, squares[4])])
    data = TrajectorySet(states, np.array([True, True]), np.array([8, 5]), ("x",))
    batch = _Batchable.of(data, torch.device("cpu"), with_deltas=True)
    model = ModeClassifier(ClassifierConfig(1, 1, (4,)))
    psi = DynamicsModel(heads=1, num_modes=1, dim=1, with_state=False)
    dyn = batch.losses(model, torch.zeros(1, 1), LossWeights(dynamics=1.0), dynamics=psi)["dyn"]
    d = batch.deltas[..., 0]  # (N, T-1): normalised s_{t+1} - s_t
    misses = [(d[0, t] - d[0, t - 1]) ** 2 for t in range(1, 7)] + [(d[1, t] - d[1, t - 1]) ** 2 for t in range(1, 4)]
    assert dyn.item() == pytest.approx(torch.stack(misses).mean().item(), rel=1e-6)
    with torch.no_grad():  # a constant pull of one normalised step, the second difference, fits exactly
        psi.bias.fill_(float(d[0, 1] - d[0, 0]))
    dyn = batch.losses(model, torch.zeros(1, 1), LossWeights(dynamics=1.0), dynamics=psi)["dyn"]
    assert dyn.item() == pytest.approx(0.0, abs=1e-10)


def test_with_controls_psi_reads_the_hand_s_change_over_the_step_it_predicts():
    # an object carried by an accelerating hand (s = t^2): its next change equals the hand's
    # change over the same step, which the hand's last change (the paper's input) misses
    from modeground.data import TrajectorySet
    from modeground.grounding.train import _Batchable

    hand = (np.arange(10, dtype=np.float32) ** 2)[None, :, None]
    data = TrajectorySet(np.concatenate([hand, 0.5 * hand], axis=-1), np.array([True]), np.array([10]), ("hand", "obj"))
    batch = _Batchable.of(data.select_features(("obj",)), torch.device("cpu"), with_deltas=True,
                          controls=data.select_features(("hand",)))
    assert batch.controls.shape == (1, 9, 1) and batch.deltas.shape == (1, 9, 1)
    model = ModeClassifier(ClassifierConfig(1, 1, (4,)))
    psi = DynamicsModel(heads=1, num_modes=1, dim=1, with_state=False, controls=1)
    assert psi.weight.shape == (1, 1, 1, 1) and psi.weight.abs().sum() == 0  # "stays where it is" at first

    def dyn():
        return batch.losses(model, torch.zeros(1, 1), LossWeights(dynamics=1.0), dynamics=psi)["dyn"].item()

    assert dyn() == pytest.approx(float((batch.deltas[0, 1:9] ** 2).mean()), rel=1e-6)  # steps 1..T-2
    with torch.no_grad():  # both changes normalised by their spread: "moves with the hand" is a weight of 1
        psi.weight.fill_(1.0)
    assert dyn() == pytest.approx(0.0, abs=1e-10)
    single = psi.keep_head(0)
    assert single.controls == 1 and torch.equal(single.weight, psi.weight)


def test_dynamics_loss_does_not_depend_on_the_sign_each_quaternion_is_written_in():
    # q and -q are one rotation: a turn about z written with random signs after the first step
    # has the changes of the same turn written with one sign (the paper's psi sees changes alone)
    from modeground.data import TrajectorySet
    from modeground.grounding.train import _Batchable

    rng = np.random.default_rng(0)
    angles = np.cumsum(rng.uniform(0.05, 0.15, size=(3, 12)), axis=1)
    quats = np.stack([np.zeros_like(angles), np.zeros_like(angles), np.sin(angles / 2), np.cos(angles / 2)], axis=-1)
    names = ("cube_quat[0]", "cube_quat[1]", "cube_quat[2]", "cube_quat[3]", "x")
    position = rng.normal(size=(3, 12, 1))
    model = ModeClassifier(ClassifierConfig(5, 1, (4,)))  # one mode: beliefs that the signs cannot move
    psi = DynamicsModel(heads=1, num_modes=1, dim=5, with_state=False)
    with torch.no_grad():
        psi.weight.add_(0.1 * torch.randn(psi.weight.shape, generator=torch.Generator().manual_seed(0)))

    def dyn(quats):
        states = np.concatenate([quats, position], axis=-1).astype(np.float32)
        batch = _Batchable.of(TrajectorySet(states, np.ones(3, bool), feature_names=names), torch.device("cpu"),
                              with_deltas=True)
        return batch.losses(model, torch.ones(1, 1), LossWeights(dynamics=1.0), dynamics=psi)["dyn"].item()

    signs = rng.choice([-1.0, 1.0], size=(3, 12, 1))
    signs[:, 0] = 1.0
    assert dyn(quats * signs) == pytest.approx(dyn(quats), rel=1e-5)


def test_no_dynamics_state_ablation_trains_the_papers_psi(small_problem):
    from modeground.grounding.ablations import ablate

    task, _, data = small_problem
    config = TrainConfig(hypotheses=2, weights=LossWeights(dynamics=1.0))
    spec, data, ablated = ablate("no_dynamics_state", task.spec(), data, config)
    assert ablated == replace(config, dynamics_sees_state=False)
    _, _, without_controls = ablate("no_dynamics_state", task.spec(), data,
                                    replace(config, dynamics_controls=("x",)))
    assert without_controls == ablated  # the paper's psi reads the state's last change, not the hand's
    full = Trainer(data, spec.feasibility_matrix(), config).dynamics
    paper = Trainer(data, spec.feasibility_matrix(), ablated).dynamics
    assert full.state_weight is not None and paper.state_weight is None
    with torch.no_grad():
        paper.bias.add_(1.0)
        deltas = torch.randn(3, 5, 2)
        assert torch.equal(paper(deltas, torch.randn(3, 5, 2)), paper(deltas, torch.zeros(3, 5, 2)))
        assert paper.keep_head(1).state_weight is None


def test_outcome_loss_puts_the_boundary_where_releases_start_to_succeed():
    # one path x = 0..1 and its replays, each let go at one step: those let go at x >= 0.85
    # succeed. Every transition is feasible, so only the outcomes say where mode 1 begins
    from modeground.data import TrajectorySet
    from modeground.spec import TaskSpec

    x = np.linspace(0, 1, 21, dtype=np.float32)
    onsets = np.arange(1, 20)
    data = TrajectorySet(np.repeat(x[None, :, None], len(onsets) + 1, axis=0), np.r_[True, x[onsets] >= 0.85],
                         feature_names=("x",), perturbations=("",) + ("gripper release",) * len(onsets),
                         perturbed_steps=np.r_[[[0, 0]], np.c_[onsets, onsets + 3]])
    grid = np.array([[[0.75], [0.9]]], dtype=np.float32)
    found = {}
    for weight in (0.0, 1.0):
        config = TrainConfig(hidden=(16,), hypotheses=2, epochs=200, race_epochs=20, anneal_epochs=20, batch_size=32,
                             weights=LossWeights(success=1.0, failure=1.0, init_final=1.0, outcome=weight))
        model, summary = train_classifier(data, TaskSpec.chain(2).feasibility_matrix(), config)
        found[weight] = model.predict(grid)[0].tolist()
        rates = summary["outcome_rates"]["gripper release"]
    assert found[1.0] == [0, 1]
    assert found[0.0] == [1, 1]  # init/final alone leave the boundary near the middle
    assert rates[0] < 0.1 and rates[1] > 0.6


def test_outcome_ablations_turn_the_loss_off():
    from modeground.grounding.ablations import ablate
    from modeground.spec import TaskSpec

    config = TrainConfig(weights=LossWeights(success=1.0, outcome=1.0))
    spec = TaskSpec.chain(2)
    for name in ("no_outcome_loss", "no_prediction_losses"):
        assert ablate(name, spec, None, config)[2].weights.outcome == 0.0


def test_heads_are_independent():
    model = ModeClassifier(ClassifierConfig(2, 3, (8,), heads=2))
    x = torch.randn(5, 2)
    model(x)[0].sum().backward()
    assert model.weights[0].grad[1].abs().sum() == 0 and model.weights[0].grad[0].abs().sum() > 0


def test_training_learns_the_regions(small_problem):
    task, _, data = small_problem
    config = TrainConfig(hypotheses=2, race_epochs=5, epochs=60, batch_size=50, seed=0)
    model, summary = train_classifier(data, task.spec().feasibility_matrix(), config)
    _, _, grid = task.grid(60)
    predicted, truth = model.predict(grid), task.true_modes(grid)
    assert mode_overlap(predicted, truth) > 0.92  # free space everywhere scores 0.875
    assert mode_miou(predicted, truth, task.num_modes) > 0.5
    assert summary["final_losses"]["fail"] < -0.9
    assert summary["history"][0]["kept"] in (0, 1)


def test_resume_matches_uninterrupted(small_problem, tmp_path):
    task, _, data = small_problem
    config = TrainConfig(hypotheses=2, race_epochs=3, epochs=8, batch_size=100, checkpoint_every=2, seed=4)
    feasibility = task.spec().feasibility_matrix()
    straight = Trainer(data, feasibility, config).run()
    interrupted = Trainer(data, feasibility, config, workdir=tmp_path)
    interrupted.config = config
    for _ in range(6):  # stop after epoch 6, past the race
        if interrupted.epoch == config.race_epochs:
            interrupted._keep_best()
        interrupted._train_epoch()
        interrupted.epoch += 1
        if interrupted.epoch % config.checkpoint_every == 0:
            interrupted._save_state()
    # the time of the earlier session counts: pretend it took 1000 s
    state = json.loads((tmp_path / "train_state.json").read_text())
    assert 0 < state["seconds"] < 1000
    (tmp_path / "train_state.json").write_text(json.dumps({**state, "seconds": 1000.0}))
    trainer = Trainer(data, feasibility, config, workdir=tmp_path)
    resumed = trainer.run(resume=True)
    x = torch.randn(20, 2)
    assert torch.allclose(resumed(x), straight(x), atol=1e-6)
    assert 1000 < trainer.seconds < 1000 + 60
    finished = Trainer(data, feasibility, config, workdir=tmp_path)
    time.sleep(0.2)  # reading a finished training back adds nothing to its time
    finished.run(resume=True)
    assert finished.seconds == pytest.approx(json.loads((tmp_path / "train_state.json").read_text())["seconds"], abs=0.1)


def test_restarts_keep_the_lowest_final_loss(small_problem, tmp_path):
    task, _, data = small_problem
    config = TrainConfig(hypotheses=2, race_epochs=3, epochs=8, batch_size=100, seed=4, restarts=3)
    feasibility = task.spec().feasibility_matrix()
    ticks = []
    model, summary = train_classifier(data, feasibility, config, workdir=tmp_path,
                                      progress=lambda epoch, stats: ticks.append(epoch))
    assert ticks == list(range(1, 25)) and config.total_epochs == 24
    losses = [r["final_loss"] for r in summary["restarts"]]
    assert [r["seed"] for r in summary["restarts"]] == [4, 5, 6] and len(set(losses)) == 3
    kept = summary["kept_restart"]
    assert losses[kept] == min(losses) == summary["final_losses"]["total"]
    alone, alone_summary = train_classifier(data, feasibility, replace(config, seed=4 + kept, restarts=1))
    x = torch.randn(20, 2)
    assert torch.allclose(model(x), alone(x), atol=1e-6)
    assert summary["train_seconds"] > alone_summary["train_seconds"]
    assert all((tmp_path / f"restart_{r}" / "train_state.json").is_file() for r in range(3))


def test_resumed_restarts_reuse_a_one_restart_training(small_problem, tmp_path):
    task, _, data = small_problem
    single = TrainConfig(hypotheses=2, race_epochs=3, epochs=8, batch_size=100, seed=4)
    feasibility = task.spec().feasibility_matrix()
    x = torch.randn(20, 2)

    def train(config, folder):
        ticks = []
        model, summary = train_classifier(data, feasibility, config, workdir=tmp_path / folder, resume=True,
                                          progress=lambda epoch, stats: ticks.append(epoch))
        return model(x), ticks, summary

    alone, ticks, _ = train(single, "one")
    assert ticks == list(range(1, 9))
    both, ticks, summary = train(replace(single, restarts=2), "one")
    assert ticks == list(range(9, 17))  # restart 0 is the one-restart run: only restart 1 trains
    fresh, _, fresh_summary = train(replace(single, restarts=2), "two")
    assert torch.allclose(both, fresh, atol=1e-6) and summary["restarts"] == fresh_summary["restarts"]
    back, ticks, _ = train(single, "two")
    assert ticks == [] and torch.allclose(back, alone, atol=1e-6)  # and restart 0 back as the one-restart run
    train(single, "other")
    _, ticks, _ = train(replace(single, lr=single.lr / 2, restarts=2), "other")
    assert ticks == list(range(1, 17))  # made with other settings: trained afresh


def test_learning_rate_schedule():
    config = TrainConfig(lr=1.0, warmup_epochs=2, race_epochs=4, epochs=10, final_lr_fraction=0.0)
    assert learning_rate(config, 0) == 0.5 and learning_rate(config, 3) == 1.0
    assert learning_rate(config, 10) == pytest.approx(0.0) and learning_rate(config, 7) == pytest.approx(0.5)


def test_metrics_hand_made():
    truth = np.array([0, 0, 1, 1, 2, 2])
    predicted = np.array([0, 1, 1, 1, 2, 0])
    assert mode_overlap(predicted, truth) == pytest.approx(4 / 6)
    assert mode_miou(predicted, truth, 3) == pytest.approx((2 / 3 + 1 / 2) / 2)
    feasibility = np.array([[0, 0, -1], [0, 0, 0], [0, 0, 0]], float)
    modes = np.array([[0, 1, 2], [0, 2, 2], [0, 1, 1]])
    assert predicted_success(modes, feasibility).tolist() == [True, False, False]
    assert label_accuracy(modes, np.array([True, True, False]), feasibility) == pytest.approx(2 / 3)
    assert segment_boundaries(np.array([0, 0, 1, 1, 1, 2])) == [(0, 0, 2), (1, 2, 5), (2, 5, 6)]


def test_kmeans_baseline_orders_clusters_by_time(small_problem):
    from modeground.baselines.kmeans import KMeansSegmenter

    _, demos, _ = small_problem
    segmenter = KMeansSegmenter(3, seed=0).fit(demos)
    modes = segmenter.predict(demos.states)
    time = np.broadcast_to(np.arange(modes.shape[1]), modes.shape)
    mean_time = [time[modes == k].mean() for k in range(3)]
    assert mean_time == sorted(mean_time)
    assert (modes[:, -1] == 2).all()  # every demo ends in the goal polygon, the latest cluster


def test_kmeans_baseline_leaves_padding_out(small_problem):
    from modeground.baselines.kmeans import KMeansSegmenter
    from modeground.data import TrajectorySet

    _, demos, _ = small_problem
    states = demos.states.copy()
    lengths = np.linspace(states.shape[1], states.shape[1] // 3, len(states)).astype(int)
    garbage = states.copy()
    for i, n in enumerate(lengths):
        states[i, n:] = states[i, n - 1]  # padding as TrajectorySet pads: the last row repeated
        garbage[i, n:] = 1e3
    fit = lambda rows: KMeansSegmenter(3, seed=0).fit(TrajectorySet(rows, demos.success, lengths)).centres
    padded = fit(states)
    np.testing.assert_array_equal(fit(garbage), padded)
    assert np.abs(padded).max() < 1e2


def test_success_weight_ramp_is_geometric():
    config = TrainConfig(weights=LossWeights(success=1000.0, failure=2.0), success_weight_start=10.0, anneal_epochs=20)
    assert loss_weights(config, 0).success == pytest.approx(10.0)
    assert loss_weights(config, 10).success == pytest.approx(100.0)
    assert loss_weights(config, 20).success == pytest.approx(1000.0) == loss_weights(config, 50).success
    assert loss_weights(config, 10).failure == 2.0
    assert loss_weights(TrainConfig(success_weight_start=None), 0) == TrainConfig().weights


def test_initial_mode_prior_counts_belief_outside_mode_zero():
    logits = torch.log(torch.tensor([[[0.7, 0.2, 0.1], [0.1, 0.1, 0.8]], [[1.0, 1e-9, 1e-9], [1.0, 1e-9, 1e-9]]]))
    assert initial_mode_prior(logits).tolist() == pytest.approx([(0.3 + 0.9) / 2, 0.0], abs=1e-6)


def test_resume_with_other_settings_is_refused(small_problem, tmp_path):
    from modeground.errors import InputError

    task, _, data = small_problem
    config = TrainConfig(hypotheses=1, race_epochs=1, epochs=2, checkpoint_every=1)
    Trainer(data, task.spec().feasibility_matrix(), config, workdir=tmp_path).run()
    with pytest.raises(InputError, match=r"other settings \(differing: lr\)"):
        Trainer(data, task.spec().feasibility_matrix(), replace(config, lr=0.5), workdir=tmp_path).run(resume=True)
    # a state saved before a setting existed resumes when that setting is at its default...
    state = json.loads((tmp_path / "train_state.json").read_text())
    del state["config"]["restarts"], state["config"]["weights"]["outcome"]
    (tmp_path / "train_state.json").write_text(json.dumps(state))
    assert Trainer(data, task.spec().feasibility_matrix(), config, workdir=tmp_path).run(resume=True) is not None
    # ...and not when it is not
    with pytest.raises(InputError, match=r"differing: weights\)"):
        Trainer(data, task.spec().feasibility_matrix(), replace(config, weights=replace(config.weights, outcome=1.0)),
                workdir=tmp_path).run(resume=True)


def test_resume_on_other_trajectories_is_refused(small_problem, tmp_path):
    from modeground.errors import InputError

    task, _, data = small_problem
    config = TrainConfig(hypotheses=1, race_epochs=1, epochs=2, checkpoint_every=1)
    Trainer(data, task.spec().feasibility_matrix(), config, workdir=tmp_path).run()
    fewer = data.subset(np.arange(len(data) - 1))
    with pytest.raises(InputError, match="trained on other trajectories"):
        Trainer(fewer, task.spec().feasibility_matrix(), config, workdir=tmp_path).run(resume=True)
    relabelled = data.subset(np.arange(len(data)))
    relabelled.success[0] = not relabelled.success[0]
    with pytest.raises(InputError, match="trained on other trajectories"):
        Trainer(relabelled, task.spec().feasibility_matrix(), config, workdir=tmp_path).run(resume=True)
    assert Trainer(data, task.spec().feasibility_matrix(), config, workdir=tmp_path).run(resume=True) is not None
    # a state saved before the digest was recorded resumes unchecked
    state = json.loads((tmp_path / "train_state.json").read_text())
    del state["data_sha256"]
    (tmp_path / "train_state.json").write_text(json.dumps(state))
    assert Trainer(fewer, task.spec().feasibility_matrix(), config, workdir=tmp_path).run(resume=True) is not None


@pytest.mark.parametrize("race_by, kept", [("labels", 1), ("loss", 2)])
def test_race_keeps_the_hypothesis_its_rule_names(small_problem, race_by, kept):
    """Head 1 predicts the most labels right; head 2 has the lowest total loss."""
    task, _, data = small_problem
    trainer = Trainer(data, task.spec().feasibility_matrix(), TrainConfig(hypotheses=3, race_by=race_by))
    trainer.full_losses = lambda: {"total": np.array([0.5, 0.4, 0.1])}
    trainer.label_accuracy = lambda: np.array([0.95, 0.99, 0.97])
    x = torch.randn(5, 2)
    expected = trainer.model(x)[kept]
    trainer._keep_best()
    assert trainer.kept_head == kept and trainer.history[-1]["kept"] == kept
    assert torch.allclose(trainer.model(x)[0], expected)


def test_batches_evaluate_each_distinct_state_once_and_match_the_full_forward(small_problem):
    """Replays repeat their demo outside the detour: the trainer keeps one row per distinct
    state, and gathering the classifier's outputs back gives the plain forward pass."""
    task, _, data = small_problem
    trainer = Trainer(data, task.spec().feasibility_matrix(), TrainConfig(hypotheses=2))
    batch = torch.tensor([3, 0, 17, 5])
    assert len(trainer.data.distinct) < 0.6 * data.states.shape[0] * data.states.shape[1]
    expected = torch.log_softmax(trainer.model(torch.from_numpy(data.states)[batch]), -1)
    assert torch.allclose(trainer.data.log_beliefs(trainer.model, batch), expected, atol=1e-5)


def test_distinct_rows_keeps_one_row_per_state():
    rows = np.array([[1.0, 2.0], [3.0, 4.0], [1.0, 2.0], [1.0, 5.0], [3.0, 4.0]], np.float32)
    distinct, where = distinct_rows(rows)
    assert len(distinct) == 3 and where.shape == (5,)
    np.testing.assert_array_equal(distinct[where], rows)
    expected, expected_where = np.unique(rows, axis=0, return_inverse=True)  # same order: same rounding
    np.testing.assert_array_equal(distinct, expected)
    np.testing.assert_array_equal(where, expected_where.ravel())


def test_training_is_reproducible():
    """The same seed gives the same weights, bit for bit (the gather of distinct states
    back to their steps must not accumulate its gradient in a thread-dependent order)."""
    from modeground.domains.nav.demos import scripted_demos
    from modeground.domains.nav.generator import generate_task
    from modeground.domains.nav.domain import augment

    task = generate_task(4, 0)
    data, _ = augment(task, scripted_demos(task, 6, seed=0), 300, 300, seed=0)
    config = TrainConfig(hypotheses=4, race_epochs=3, epochs=6)
    weights = [torch.cat([w.flatten() for w in Trainer(data, task.spec().feasibility_matrix(), config).run().weights])
               for _ in range(2)]
    assert torch.equal(weights[0], weights[1])


def test_boundary_points_are_the_cells_beside_another_mode():
    from modeground.domains.nav.probes import boundary_points

    predicted = np.zeros((3, 4), int)
    predicted[:, 0] = 1
    points = np.arange(24).reshape(12, 2)
    assert np.array_equal(boundary_points(predicted, points), points[[0, 1, 4, 5, 8, 9]])


def test_boundary_sides_name_each_boundary_cell_and_a_neighbour_of_another_mode():
    from modeground.domains.nav.probes import boundary_points, boundary_sides
    predicted = np.array([[0, 0, 1], [0, 2, 1], [0, 0, 0]])
    points = np.arange(9.0)[:, None]
    assert boundary_points(predicted, points).ravel().tolist() == [1, 2, 3, 4, 5, 7, 8]
    assert boundary_sides(predicted).tolist() == [[0, 2], [1, 0], [0, 2], [2, 0], [1, 0], [0, 2], [0, 1]]


def test_fine_tune_starts_from_the_given_model(small_problem):
    from modeground.grounding.refine import RefineConfig, fine_tune

    task, _, data = small_problem
    feasibility = task.spec().feasibility_matrix()
    model, _ = train_classifier(data, feasibility, TrainConfig(hidden=(16, 16), hypotheses=1, race_epochs=1,
                                                               epochs=10, batch_size=50))
    _, _, grid = task.grid(40)
    still, _ = fine_tune(model, data, feasibility, TrainConfig(batch_size=50), RefineConfig(epochs=1, lr=1e-12))
    assert np.array_equal(still.predict(grid), model.predict(grid))
    moved, losses = fine_tune(model, data, feasibility, TrainConfig(batch_size=50), RefineConfig(epochs=5, lr=1e-2))
    assert not torch.equal(moved.weights[0], model.weights[0])
    assert set(losses) == {"succ", "fail", "init_final", "total"}


def test_the_race_scores_labels_balanced_so_calling_every_replay_a_failure_does_not_win(small_problem):
    # 30 successes and 120 failures: a head that calls every replay a failure is right 80 % of
    # the time; one right on every success and half the failures, 60 %. The race keeps the second.
    task, _, data = small_problem
    successes, failures = np.flatnonzero(data.success)[:30], np.flatnonzero(~data.success)[:120]
    subset = data.subset(np.concatenate([successes, failures]))
    feasibility = task.spec().feasibility_matrix()
    trainer = Trainer(subset, feasibility, TrainConfig(hypotheses=2, seed=0))
    truth = task.true_modes(subset.states)  # (N, T): predicts every label
    assert (predicted_success(truth, feasibility) == subset.success).all()
    never = np.zeros_like(truth)  # never leaves the first mode: a failure everywhere
    half_right = truth.copy()
    half_right[30::2] = truth[0]  # a success's modes on every other failure
    heads = np.stack([never, half_right])
    eye = torch.eye(task.num_modes)
    trainer.data.log_beliefs = lambda model, rows=slice(None): torch.log(eye[heads[:, rows]] + 1e-9)
    assert trainer.label_accuracy() == pytest.approx([0.5, (1.0 + 0.5) / 2])
    trainer._keep_best()
    assert trainer.kept_head == 1


def test_a_small_set_keeps_the_schedule_s_updates():
    config = TrainConfig(epochs=60, race_epochs=10, warmup_epochs=5, anneal_epochs=20, checkpoint_every=25,
                         batch_size=100, min_updates=2400)
    assert config.for_trajectories(4000) is config  # 40 batches x 60 epochs: 2400 already
    assert replace(config, min_updates=0).for_trajectories(50) == replace(config, min_updates=0)
    small = config.for_trajectories(1000)  # 10 batches: every epoch count 4 times as long
    assert (small.epochs, small.race_epochs, small.warmup_epochs, small.anneal_epochs, small.checkpoint_every) == \
        (240, 40, 20, 80, 100)
    assert small.for_trajectories(1000) == small
    odd = config.for_trajectories(250)  # 3 batches: 800 epochs, the others rounded up
    assert (odd.epochs, odd.race_epochs, odd.anneal_epochs) == (800, 134, 267)


def test_training_on_a_small_set_runs_the_stretched_schedule(small_problem):
    task, _, data = small_problem  # 300 trajectories: 3 batches of 100
    config = TrainConfig(hypotheses=2, race_epochs=2, epochs=4, batch_size=100, seed=0, min_updates=24, restarts=2)
    ticks = []
    _, summary = train_classifier(data, task.spec().feasibility_matrix(), config,
                                  progress=lambda epoch, stats: ticks.append(epoch))
    assert summary["epochs"] == 8 and summary["history"][0]["epoch"] == 4  # the race at its stretched epoch
    assert len(ticks) == 16 and ticks[-1] == pytest.approx(config.total_epochs)  # counted in the given epochs
