import numpy as np
import pytest

from modeground.domains.nav.demos import scripted_demos
from modeground.domains.nav.domain import augment
from modeground.domains.nav.generator import generate_task
from modeground.domains.nav.perturb import (
    BoundaryProbes,
    perturb_detour,
    perturb_impulse,
    perturb_probe,
    probe_contexts,
)
from modeground.domains.nav.probes import boundary_points, boundary_sides
from modeground.spec import TaskSpec


@pytest.fixture(scope="module")
def setting():
    task = generate_task(4, 0)
    return task, scripted_demos(task, 5, seed=0)


@pytest.mark.parametrize("kind", ["detour", "impulse", "mixed"])
def test_augment_counts_and_labels(setting, kind):
    task, demos = setting
    data, report = augment(task, demos, 120, 80, seed=3, kind=kind)
    assert data.states.shape == (200, 100, 2)
    assert data.success.sum() == 120
    assert (task.success(data.states) == data.success).all()
    assert 0 < report.raw_success_fraction < 1
    again, _ = augment(task, demos, 120, 80, seed=3, kind=kind)
    assert np.array_equal(again.states, data.states)


def test_perturbations_keep_start_and_end(setting):
    task, demos = setting
    rng = np.random.default_rng(0)
    for fn in (perturb_detour, perturb_impulse):
        out = fn(demos.states, rng, 300, task.bounds)
        starts = np.isclose(out[:, None, 0], demos.states[None, :, 0]).all(-1).any(1)
        ends = np.isclose(out[:, None, -1], demos.states[None, :, -1]).all(-1).any(1)
        assert starts.all() and ends.all()


def test_detour_passes_through_z():
    demo = np.stack([np.linspace(0, 9, 10), np.zeros(10)], axis=1)[None].astype(np.float32)
    bounds = np.array([[-8.0, 8.0], [-8.0, 8.0]])
    out = perturb_detour(demo, np.random.default_rng(1), 50, bounds)
    assert (np.abs(out[..., 1]).max(axis=1) > 0.5).mean() > 0.8  # most leave the line y = 0


def test_unknown_kind_rejected(setting):
    task, demos = setting
    with pytest.raises(ValueError, match="'teleport'; expected one of detour, impulse, mixed"):
        augment(task, demos, 1, 1, seed=0, kind="teleport")


def test_one_class_request_rejected(setting):
    task, demos = setting
    with pytest.raises(ValueError, match="expected at least one of each"):
        augment(task, demos, 10, 0, seed=0)


def test_probe_contexts_on_a_chain_with_reversals():
    feasibility = TaskSpec.chain(5, allow_reversal=True).feasibility_matrix()
    assert probe_contexts(feasibility, 3, 4).tolist() == [2]  # 2 -> 3 -> 2 is direct, 2 -> 4 is not
    assert probe_contexts(feasibility, 0, 1).tolist() == [2]
    assert probe_contexts(feasibility, 0, 2).tolist() == [0, 2, 3]


def test_probes_jump_to_a_boundary_point_from_a_context_that_decides_it(setting):
    task, demos = setting
    _, _, grid = task.grid(50)
    truth = task.true_modes(grid).reshape(50, 50)
    feasibility = TaskSpec.chain(task.num_modes, allow_reversal=True).feasibility_matrix()
    probes = BoundaryProbes(boundary_points(truth, grid), boundary_sides(truth),
                            task.true_modes(demos.states), feasibility)
    replays = perturb_probe(demos.states, np.random.default_rng(0), 300, task.bounds, probes, jitter=0.0)
    changed = np.argwhere((replays != demos.states[:, None]).any(-1).all(0))  # (replay, step) differing from every demo
    assert np.array_equal(changed[:, 0], np.arange(300)), "each replay leaves its demo at one step"
    rows, steps = changed[:, 0], changed[:, 1]
    point, context = task.true_modes(replays[rows, steps]), task.true_modes(replays[rows, steps - 1])
    distance = np.linalg.norm(replays[rows, steps][:, None] - probes.points[None], axis=-1).min(1)
    assert distance.max() < 1e-5
    assert (context == task.true_modes(replays[rows, steps + 1])).all()
    round_trip = (feasibility == 0) & (feasibility.T == 0)
    # the label is the answer to the question the probe asks: can the point's true mode be
    # entered from the context and left to it again?
    assert np.array_equal(task.success(replays[rows]), round_trip[context, point])
    assert 0.2 < task.success(replays).mean() < 0.8


def test_uncertain_points_are_drawn_where_the_weight_is_and_uniformly_without_any():
    from modeground.domains.nav.probes import uncertain_points

    points = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    rng = np.random.default_rng(0)
    drawn = uncertain_points(points, np.array([0.0, 0.0, 3.0, 0.0]), rng, 200, np.array([0.5, 0.5]))
    assert np.all(np.abs(drawn - [0.0, 1.0]) <= 0.25)  # inside the one weighted point's cell
    spread = uncertain_points(points, np.zeros(4), rng, 400, np.array([0.5, 0.5]))
    nearest = np.abs(spread[:, None] - points[None]).sum(-1).argmin(1)
    assert np.bincount(nearest, minlength=4).min() > 60


def test_a_detour_given_its_targets_passes_through_them():
    demos = np.linspace([0.0, 0.0], [1.0, 0.0], 20)[None].astype(np.float32)
    targets = np.array([[0.5, 3.0], [0.2, -2.0]])
    replays = perturb_detour(demos, np.random.default_rng(1), 2, np.array([[-5.0, 5.0], [-5.0, 5.0]]), targets)
    for replay, target in zip(replays, targets):
        assert np.abs(replay[:, 1]).max() <= abs(target[1]) + 1e-6
        assert np.abs(replay[:, 1]).max() > 0.3 * abs(target[1])  # it heads for the target, not elsewhere


def test_replays_aimed_by_uncertainty_detour_to_where_the_grounding_is_unsure():
    from modeground.domains.nav.domain import NavDomain

    task = generate_task(3, 0)
    domain = NavDomain(task)
    demos = domain.demonstrations(4, 0)
    edge = task.bounds[0, 0] + 1.5  # the grounding is unsure left of here, where no demonstration goes
    assert demos.states[..., 0].min() > edge + 1.0
    draw = domain.uncertain_replays(lambda states: (states[..., 0] < edge).astype(np.float32), task.spec(), demos)
    replays = draw(50, np.random.default_rng(0))
    assert replays.shape == (50, *demos.states.shape[1:])
    uniform = domain.draw_replays(demos, 50, np.random.default_rng(0))
    reach, reach_uniform = (r[..., 0].min(axis=1) < edge + 1.0 for r in (replays, uniform))
    assert reach.mean() > 0.8 > 0.3 > reach_uniform.mean()  # the detours head into the unsure strip


def test_probes_of_a_mode_the_demonstrations_cross_in_one_step_jump_from_another_step():
    demos = np.stack([np.linspace(-5, 5, 10), np.zeros(10)], axis=1)[None].astype(np.float32)
    modes = np.array([[0, 0, 0, 1, 2, 2, 2, 2, 2, 2]])  # mode 1 never holds for two steps
    feasibility = np.zeros((3, 3))  # every transition direct: no context decides, a point's own modes are tried
    probes = BoundaryProbes(np.array([[0.0, 1.0], [1.0, 1.0]]), np.array([[1, 2], [1, 0]]), modes, feasibility)
    replays = perturb_probe(demos, np.random.default_rng(0), 50, np.array([[-8.0, 8.0], [-8.0, 8.0]]), probes,
                            jitter=0.0)
    moved = (replays != demos).any(-1)
    assert (moved.sum(1) == 1).all()  # one jump each; from mode 1, which holds no step, from any step
    assert set(np.unique(replays[moved][:, 1])) == {1.0}
