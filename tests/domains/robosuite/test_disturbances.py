"""The execution disturbances' schedule: the authors' pushes, gripper openings, pairing."""

import numpy as np

from modeground.domains.robosuite.disturbances import DisturbanceConfig, draw_episode, draw_episodes


def test_pushes_follow_the_authors_schedule():
    config = DisturbanceConfig()
    draws = draw_episodes(0, 200, 400, config)
    for draw in draws:
        assert len(draw.pushes) <= 2 and len(draw.openings) <= 1
        starts = [start for start, _ in draw.pushes]
        assert starts == sorted(starts) and all(b - a >= config.push_steps for a, b in zip(starts, starts[1:]))
        for _, direction in draw.pushes:
            assert np.linalg.norm(direction) == np.float64(1.0) or abs(np.linalg.norm(direction) - 1) < 1e-9
            assert direction[2] > 0  # up, never into the table
        for _, steps in draw.openings:
            assert 5 <= steps <= 20
    # a 10 % chance per step: the first push comes after about 10 steps
    first = [d.pushes[0][0] for d in draws]
    assert 5 < np.mean(first) < 15
    assert 0.9 < np.mean([len(d.openings) for d in draws]) <= 1.0  # 1 % per step over 400 steps


def test_a_push_adds_its_strength_for_its_steps_only():
    config = DisturbanceConfig()
    draw = draw_episode(0, 3, 400, config)
    start, direction = draw.pushes[0]
    np.testing.assert_allclose(draw.push(start, config), direction)
    np.testing.assert_allclose(draw.push(start + config.push_steps, config) if len(draw.pushes) == 1
                               or draw.pushes[1][0] != start + config.push_steps else np.zeros(3), np.zeros(3))
    assert not draw.push(start - 1, config).any()


def test_episodes_depend_on_the_seed_and_index_alone():
    assert draw_episode(4, 7, 400) == draw_episodes(4, 10, 400)[7]
    assert draw_episode(4, 7, 400) != draw_episode(4, 8, 400)
    assert draw_episode(4, 7, 400).placement != draw_episode(5, 7, 400).placement
