import numpy as np
import pytest

from modeground.envs.polygon_demos import scripted_demos
from modeground.envs.polygon_generator import generate_task
from modeground.perturb import augment, perturb_detour, perturb_impulse


@pytest.fixture(scope="module")
def setting():
    task = generate_task(4, 0)
    return task, scripted_demos(task, 5, seed=0)


@pytest.mark.parametrize("kind", ["detour", "impulse", "mixed"])
def test_augment_counts_and_labels(setting, kind):
    task, demos = setting
    data, report = augment(demos, task.success, task.bounds, 120, 80, seed=3, kind=kind)
    assert data.states.shape == (200, 100, 2)
    assert data.success.sum() == 120
    assert (task.success(data.states) == data.success).all()
    assert 0 < report.raw_success_fraction < 1
    again, _ = augment(demos, task.success, task.bounds, 120, 80, seed=3, kind=kind)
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
    with pytest.raises(ValueError, match="unknown perturbation"):
        augment(demos, task.success, task.bounds, 1, 1, seed=0, kind="teleport")


def test_one_class_request_rejected(setting):
    task, demos = setting
    with pytest.raises(ValueError, match="at least 1"):
        augment(demos, task.success, task.bounds, 10, 0, seed=0)


def test_detours_near_given_points_pass_by_them(setting):
    task, demos = setting
    target = np.array([[6.0, -6.0]])
    rng = np.random.default_rng(2)

    def closest(states):
        return np.linalg.norm(states - target, axis=-1).min(axis=1)

    steered = closest(perturb_detour(demos.states, rng, 200, task.bounds, near=target, jitter=0.0))
    uniform = closest(perturb_detour(demos.states, rng, 200, task.bounds))
    assert np.median(steered) < 0.5 < 2.0 < np.median(uniform)


def test_near_points_only_steer_detours(setting):
    task, demos = setting
    with pytest.raises(ValueError, match="detours only"):
        augment(demos, task.success, task.bounds, 1, 1, seed=0, kind="impulse", near=np.zeros((1, 2)))
