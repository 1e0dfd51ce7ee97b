"""The environment, the expert's demonstrations, replays and the episode file."""

import numpy as np
import pytest

from modeground.domains.metaworld.episode import load_episodes, save_episodes
from modeground.domains.metaworld.rollouts import SUCCESS_HOLD, path_of, replay
from modeground.domains.metaworld.tasks import TASKS
from modeground.errors import InputError
from modeground.manipulation.paths import Perturbation, ReplayConfig

pytestmark = pytest.mark.metaworld
TASK = TASKS["pick-place-v3"]


def test_a_placement_restores_the_episode_start(pick_place):
    sim, demos = pick_place
    sim.reset(demos[1].placement)
    first = sim.features()
    sim.reset(demos[0].placement)
    assert np.allclose(sim.features(), demos[0].features[0])
    assert not np.allclose(first, demos[0].features[0])  # two placements, two starts


def test_features_are_the_observed_poses(pick_place):
    sim, demos = pick_place
    sim.reset(demos[0].placement)
    row = dict(zip(TASK.feature_names, sim.features()))
    puck, hand = sim.env._get_pos_objects(), sim.env.get_endeff_pos()
    assert np.allclose([row[f"puck_pos[{i}]"] for i in range(3)], puck, atol=1e-6)
    assert np.allclose([row[f"puck_to_robot0_eef_pos[{i}]"] for i in range(3)], puck - hand, atol=1e-6)
    assert np.allclose([row[f"goal_pos[{i}]"] for i in range(3)], sim.env._target_pos, atol=1e-6)
    assert row["gripper_state"] == pytest.approx(1.0, abs=0.01)  # open at the start


def test_an_expert_demonstration_succeeds_through_every_mode_in_order(pick_place):
    _, demos = pick_place
    for demo in demos:
        modes = demo.true_modes()
        assert demo.success
        assert (np.diff(modes) >= 0).all() and set(modes.tolist()) == {0, 1, 2}
        # it ends once success has held 10 steps; the state after the last action is not a row
        assert modes[-1] == 2 and (modes == 2).sum() == SUCCESS_HOLD - 1


def test_a_plain_replay_succeeds_at_the_demonstrations_pace(pick_place):
    sim, demos = pick_place
    for demo in demos:
        replayed = replay(sim, path_of(TASK, demo), Perturbation(), ReplayConfig())
        assert replayed.success
        assert len(demo) <= len(replayed) <= 1.15 * len(demo)


def test_letting_go_while_carrying_fails_and_toggling_before_the_grasp_does_not(pick_place):
    sim, demos = pick_place
    demo = demos[1]
    # demonstration 0's goal is 3 cm over the table: the open hand pushes a dropped puck
    # there, and that succeeds; this one's is 18 cm up
    assert demo.features[0, TASK.feature_names.index("goal_pos[2]")] > 0.15
    carry = np.flatnonzero(demo.true_modes() == 1)
    path = path_of(TASK, demo)
    dropped = replay(sim, path, Perturbation(kind="gripper", toggle_start=int(carry[len(carry) // 2]),
                                             toggle_steps=25), ReplayConfig())
    early = replay(sim, path, Perturbation(kind="gripper", toggle_start=2, toggle_steps=5), ReplayConfig())
    assert not dropped.success and early.success
    assert (dropped.actions[carry[len(carry) // 2], 3] < 0) and (path.gripper[carry[len(carry) // 2]] > 0)


def test_the_episode_file_round_trip_and_its_refusals(pick_place, tmp_path):
    _, demos = pick_place
    path = tmp_path / "demos.hdf5"
    save_episodes(path, TASK.name, demos)
    loaded = load_episodes(path, TASK.name, len(TASK.feature_names))
    assert [len(e) for e in loaded] == [len(e) for e in demos]
    assert np.array_equal(loaded[1].events, demos[1].events) and loaded[1].attrs == demos[1].attrs
    assert np.array_equal(loaded[0].placement, demos[0].placement) and loaded[0].success
    with pytest.raises(InputError, match="of the task 'pick-place-v3'; expected 'hammer-v3'"):
        load_episodes(path, "hammer-v3", 10)
    with pytest.raises(InputError, match=r"features has shape \(\d+, 16\); expected \(T, 9\)"):
        load_episodes(path, TASK.name, 9)
    (tmp_path / "junk.hdf5").write_text("not hdf5")
    with pytest.raises(InputError, match="not a modeground Meta-World episode file"):
        load_episodes(tmp_path / "junk.hdf5", TASK.name, 16)


@pytest.mark.parametrize("name", ["assembly-v3", "hammer-v3"])
def test_the_other_tasks_expert_reaches_its_last_mode(name):
    pytest.importorskip("metaworld", reason="the [metaworld] extra is not installed")
    from modeground.domains.metaworld.rollouts import expert_demo
    from modeground.domains.metaworld.sim import MetaWorldSim

    task = TASKS[name]
    demo = expert_demo(MetaWorldSim(task), 3)
    modes = demo.true_modes()
    assert demo.success and (np.diff(modes) >= 0).all() and set(modes.tolist()) == set(range(task.num_modes))


def test_a_push_release_records_where_its_toggle_began(pick_place):
    from modeground.manipulation.paths import draw_push_release, release_onset

    sim, demos = pick_place
    path = path_of(TASK, demos[1])
    held = np.flatnonzero(path.gripper > 0)
    start = int(held[0]) + 25  # well inside the hold: the fingers have closed
    pushed = replay(sim, path, draw_push_release(path, start, ReplayConfig(), np.random.default_rng(0)),
                    ReplayConfig())
    p = pushed.attrs["perturbation"]
    assert p["push_began"] >= start and p["toggle_start"] > p["push_began"]
    assert release_onset(pushed, 20)[:2] == ("push release", p["toggle_start"])
