import numpy as np
from gymnasium.utils.env_checker import check_env

from modeground.domains.nav.demos import resample_paths, scripted_demos
from modeground.domains.nav.env import PolygonNavEnv
from modeground.domains.nav.generator import generate_task


def test_env_passes_gymnasium_checker(square_task):
    check_env(PolygonNavEnv(square_task), skip_render_check=True)


def test_env_terminates_on_invalid_transition(square_task):
    env = PolygonNavEnv(square_task)
    env.reset(seed=0, options={"start": [3.0, 2.05]})  # free space just above polygon 2
    _, reward, terminated, _, info = env.step(np.array([0.0, -0.1]))
    assert terminated and reward == 0 and info["invalid_transition"] and info["mode"] == 2


def test_env_reaches_goal_and_clips_actions(square_task):
    env = PolygonNavEnv(square_task)
    obs, _ = env.reset(seed=0, options={"start": [-0.5, 1.0]})
    for _ in range(200):
        previous = obs
        obs, reward, terminated, truncated, info = env.step(np.array([5.0, 0.0]))
        assert np.linalg.norm(obs - previous) <= 0.1 + 1e-6
        if terminated:
            break
    assert reward == 1.0 and info["success"] and info["mode"] == 3


def test_env_truncates(square_task):
    env = PolygonNavEnv(square_task, max_steps=5)
    env.reset(seed=0, options={"start": [-5.0, -5.0]})
    for _ in range(5):
        *_, terminated, truncated, _ = env.step(np.zeros(2))
    assert truncated and not terminated


def test_scripted_demos_succeed_and_vary():
    task = generate_task(5, 3)
    demos = scripted_demos(task, 6, seed=1)
    assert demos.states.shape == (6, 100, 2)
    assert task.success(demos.states).all()
    assert (task.true_modes(demos.states[:, 0]) == 0).all()
    assert np.ptp(demos.states[:, 0], axis=0).min() > 0.5  # starts differ


def test_resample_keeps_ends_and_spacing():
    vertices = np.array([[[0, 0], [1, 0], [1, 1], [1, 1]], [[0, 0], [3, 0], [0, 0], [0, 0]]], float)
    out = resample_paths(vertices, np.array([3, 2]), 11)
    assert np.allclose(out[:, 0], 0) and np.allclose(out[0, -1], [1, 1]) and np.allclose(out[1, -1], [3, 0])
    steps = np.linalg.norm(np.diff(out, axis=1), axis=-1)
    assert np.allclose(steps[0], 0.2) and np.allclose(steps[1], 0.3)
