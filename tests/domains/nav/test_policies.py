"""Policies, rollouts, the perturbation schedule and failure explanations on small tasks."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from modeground.domains.nav.task import PolygonTask
from modeground.domains.nav.demos import scripted_demos
from modeground.domains.nav.env import PolygonNavEnv
from modeground.domains.nav.batch import EpisodeDraws, NavBatch, PerturbationConfig, step_space
from modeground.grounding.train import TrainConfig, train_classifier
from modeground.policies import bc
from modeground.domains.nav.policies import METHODS, PolicyEvalConfig, make_policy, run_episodes
from modeground.policies.mode_bc import pseudo_attractors
from modeground.policies.monitor import track_modes
from modeground.policies.planner import PlanningPolicy
from modeground.domains.nav.rollout import rollout


@pytest.fixture(scope="module")
def trained(small_problem):
    """The two-squares task and a classifier trained on it."""
    task, demos, data = small_problem
    config = replace(TrainConfig(), epochs=120, hypotheses=2, race_epochs=20, anneal_epochs=20)
    model, _ = train_classifier(data, task.spec().feasibility_matrix(), config)
    return task, demos.states, model


@pytest.mark.parametrize("name", METHODS)
def test_each_policy_reaches_the_goal(trained, name):
    task, demos, model = trained
    config = PolicyEvalConfig(episodes=8, seeds=1, max_steps=600)
    policy = make_policy(name, model, task.spec(), demos, task, [0], config)
    result = run_episodes(task, policy, model, config, seed=0, seeds=1, perturb=False, record=8)
    assert result.success[1], result.failures  # a fixed episode
    if name == "glide_planning":
        assert result.success.mean() >= 0.75
    goal = task.true_modes(result.trajectories[1, result.lengths[1] - 1])
    assert goal == task.goal_mode


class ToPolygonOne:
    """Walks to the first polygon's centre and stays: leaves the start mode, never finishes."""

    name = "to_polygon_one"

    def __init__(self, task: PolygonTask):
        self.target = task.polygons[0].mean(0)

    def reset(self, members, states):
        pass

    def act(self, index, states):
        return (self.target - states).clip(-0.1, 0.1)


def test_perturbations_follow_the_rules(square_task):
    config = PerturbationConfig(probability=0.2, min_gap=100, max_count=3)
    draws = EpisodeDraws.draw(square_task, 30, seed=4, perturbation=config)
    batch = NavBatch(square_task, draws, perturb=True, max_steps=700, perturbation=config)
    policy = ToPolygonOne(square_task)
    positions, moved_modes = [batch.states.copy()], [batch.modes.copy()]  # moved: before any teleport
    while len(index := batch.running):
        actions = policy.act(index, batch.states[index])
        moved = np.clip(batch.states[index] + step_space(square_task).clip(actions), -8, 8)
        step_modes = batch.modes.copy()
        step_modes[index] = square_task.true_modes(moved)
        batch.step(index, actions)
        positions.append(batch.states.copy())
        moved_modes.append(step_modes)
    modes = np.array(moved_modes)
    per_episode = {}
    for episode, step in batch.teleports:
        per_episode.setdefault(episode, []).append(step)
    assert per_episode and max(len(v) for v in per_episode.values()) == 3  # some reach the cap, none pass it
    for episode, steps in per_episode.items():
        assert np.all(np.diff(steps) >= 100)
        first_left = np.flatnonzero(modes[:, episode] != 0)[0]
        assert steps[0] >= first_left  # only once the agent has left the start mode
        for n, step in enumerate(steps):
            landed = positions[step][episode]
            assert square_task.true_modes(landed) == 0
            assert np.allclose(landed, draws.targets[episode, n])  # the episode's own draws
    unperturbed = NavBatch(square_task, draws, perturb=False, max_steps=700, perturbation=config)
    while len(index := unperturbed.running):
        unperturbed.step(index, policy.act(index, unperturbed.states[index]))
    assert unperturbed.teleports == []


def test_batched_and_single_episode_rollouts_agree(trained):
    task, demos, model = trained
    draws = EpisodeDraws.draw(task, 6, seed=3)
    for name in ("glide_bc", "glide_planning"):
        policy = make_policy(name, model, task.spec(), demos, task, [0], PolicyEvalConfig())
        batched = rollout(task, policy, draws, perturb=True, max_steps=800, record=6)
        for episode in (0, 3, 5):
            env = PolygonNavEnv(task, max_steps=800)
            state, _ = env.reset(options={"draws": draws[episode:episode + 1], "perturb": True})
            policy.reset(np.zeros(1, dtype=np.int64), state[None])
            states, done = [state], False
            while not done:
                state, _, terminated, truncated, info = env.step(policy.act(np.zeros(1, dtype=np.int64), state[None])[0])
                states.append(state)
                done = terminated or truncated
            length = batched.lengths[episode]
            assert len(states) == length and info["success"] == batched.success[episode]
            # Same outcome; states equal up to the rounding of batched against single-row matmuls.
            np.testing.assert_allclose(np.array(states), batched.trajectories[episode, :length], atol=1e-3)


class StraightDown:
    """A hand-made failing trajectory: from free space above square 2 straight down into it."""

    name = "straight_down"

    def reset(self, members, states):
        pass

    def act(self, index, states):
        return np.tile([0.0, -0.1], (len(index), 1))


class TrueModes:
    """A classifier that is always right, so the monitor's reading is known."""

    def __init__(self, task):
        self.predict = task.true_modes


def test_failure_explanation_names_the_transition(square_task):
    draws = EpisodeDraws(np.array([[-6.0, 6.0], [3.0, 3.05]], dtype=np.float32), np.ones((2, 3), dtype=np.int64),
                         np.zeros((2, 3, 2), dtype=np.float32))
    result = rollout(square_task, StraightDown(), draws, max_steps=200, classifier=TrueModes(square_task), record=2)
    assert list(result.status) == [NavBatch.TIMEOUT, NavBatch.INVALID]
    timeout, failure = result.failures
    assert timeout.timeout and timeout.step == 200
    assert (failure.episode, failure.true_from, failure.true_to) == (1, 0, 2)
    assert failure.step == 11 and failure.position[0] == 3.0 and 1.9 < failure.position[1] <= 2.0
    assert (failure.predicted_from, failure.predicted_to) == (0, 2)
    assert np.allclose(result.trajectories[1, failure.step], failure.position)
    names = [m.name for m in square_task.spec().modes]
    text = failure.text(names, square_task.spec().feasibility_matrix())
    assert text.startswith("episode 1: invalid transition free_space -> polygon_2 at step 11, at (3.00, 1.95)")
    assert "the classifier saw free_space -> polygon_2, which the plan forbids (skips 1 mode)" in text


def test_mode_tracking_trusts_the_plan_over_the_classifier():
    feasibility = np.array([[0, 0, -1], [0, 0, 0], [0, 0, 0]])
    believed = np.array([0, 0, 1, 0, 1, 1])
    predicted = np.array([1, 2, 2, 2, 0, 2])
    pushed = np.array([False, False, False, True, False, True])
    # 0->1 allowed; 0->2 forbidden: stay; 1->2 allowed; pushed: start over, whatever the
    # classifier says (last: a push into what it calls mode 2); 1->0 allowed
    np.testing.assert_array_equal(track_modes(believed, predicted, pushed, feasibility), [1, 0, 2, 0, 0, 0])


def test_pseudo_attractors_by_hand():
    demos = np.array([[[0, 0], [1, 0], [2, 0], [3, 0]], [[0, 2], [1, 2], [3, 2], [4, 2]]], dtype=float)
    modes = np.array([[0, 1, 1, 2], [0, 0, 1, 2]])
    attractors = pseudo_attractors(demos, modes, 3)
    np.testing.assert_allclose(attractors, [[2, 1], [3.5, 1], [3.5, 1]])  # entries into 1 and 2; final states


def test_regressors_train_on_the_picked_device_and_fit_each_dataset(monkeypatch):
    """Without a device, BC trains where ``pick_device`` says (CUDA when there is one), and
    each member learns its own dataset; with one, it uses that."""
    picked = []
    monkeypatch.setattr(bc, "pick_device", lambda: picked.append(1) or torch.device("cpu"))
    rng = np.random.default_rng(0)
    x = [rng.uniform(-1, 1, (n, 2)).astype(np.float32) for n in (200, 120)]
    y = [x[0] @ np.array([[1.0], [2.0]], np.float32), x[1] @ np.array([[-3.0], [0.5]], np.float32)]
    model = bc.fit_regressors(x, y, bc.BCConfig(epochs=300))
    assert picked and all(p.device.type == "cpu" for p in model.parameters())
    probe = np.array([[0.5, -0.5], [0.2, 0.4]], np.float32)
    np.testing.assert_allclose(model.predict(probe, np.array([0, 1])), [[-0.5], [-0.4]], atol=0.05)
    bc.fit_regressors(x, y, bc.BCConfig(epochs=1), device="cpu")
    assert len(picked) == 1


def test_planner_leaves_a_forbidden_mode_the_shortest_way(square_task):
    """Thrown into polygon 2 just below its top edge, the planner (back in the plan's first
    mode) steps straight up out of it instead of heading for its tree through the polygon."""
    demos = scripted_demos(square_task, 4, seed=0).states
    policy = PlanningPolicy(TrueModes(square_task), square_task.spec().feasibility_matrix(), demos,
                            step_space(square_task), [0])
    start = np.array([[3.0, 1.9]], dtype=np.float32)
    policy.reset(np.zeros(1, dtype=np.int64), start)
    assert policy.target[0] == -1  # not joined to the tree from inside the forbidden mode
    action = policy.act(np.arange(1), start)
    np.testing.assert_allclose(action[0], [0.0, 0.1], atol=0.02)


def test_planner_joins_trees_smaller_than_its_candidate_count(square_task):
    """An RRT that found little free space has fewer nodes than the candidates tried when
    joining, and the trees of other seeds are padded to the largest: a state joins a real
    node of its own tree, never the padding."""
    from modeground.policies.planner import PlannerConfig, _costs_to_root

    demos = scripted_demos(square_task, 4, seed=0).states
    policy = PlanningPolicy(TrueModes(square_task), square_task.spec().feasibility_matrix(), demos,
                            step_space(square_task), [0, 1], PlannerConfig(nodes=1))
    assert policy.nodes.shape == (2, 1, 2)  # the roots alone
    root = policy.nodes[0, 0]
    policy.nodes = np.stack([[root, root + [0.3, 0.0]], [root, [np.inf, np.inf]]]).astype(np.float32)
    policy.parents = np.array([[-1, 0], [-1, -1]])
    policy.costs = np.stack([_costs_to_root(n, p) for n, p in zip(policy.nodes, policy.parents)])
    states = np.stack([root + [0.35, 0.0], root + [0.35, 0.0]]).astype(np.float32)
    policy.reset(np.array([0, 1]), states)
    assert policy.target.tolist() == [0, 0]  # each joins its root (the shortest way home), a real node
