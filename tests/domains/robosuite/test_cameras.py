import numpy as np
import pytest

from modeground.errors import InputError

pytestmark = pytest.mark.robosuite


@pytest.fixture(scope="module")
def mask_renderer():
    pytest.importorskip("robosuite", reason="the [robosuite] extra is not installed")
    from modeground.domains.robosuite.cameras import SceneRenderer
    from modeground.domains.robosuite.tasks import TASKS

    return SceneRenderer(TASKS["lift"], "mask", 84)


def _cube_at(sim, xy) -> np.ndarray:
    """The flattened state of the reset scene with the cube moved to ``xy`` on the table."""
    joint = sim.env.cube.joints[0]
    qpos = np.array(sim.env.sim.data.get_joint_qpos(joint))
    qpos[:2] = xy
    sim.env.sim.data.set_joint_qpos(joint, qpos)
    sim.env.sim.forward()
    return sim.state()


def test_the_mask_shows_the_cube_under_the_hand_and_nothing_once_it_is_moved_away(mask_renderer):
    sim = mask_renderer.sim
    sim.reset(0)
    eef = sim.raw_poses()["eef_pos"]
    under, away = _cube_at(sim, eef[:2]), _cube_at(sim, eef[:2] + [0.0, 0.6])
    masks = mask_renderer.render(np.stack([under, away]))
    assert masks.shape == (2, 84, 84, 1) and set(np.unique(masks)) <= {0, 255}
    rows, cols = np.nonzero(masks[0, ..., 0])
    assert len(rows) > 20  # the cube, seen from the hand above it
    assert 10 <= rows.mean() <= 74 and 10 <= cols.mean() <= 74
    assert not masks[1].any()  # off the table's side, out of the hand's view


def test_the_camera_renders_the_states_behind_registered_feature_rows(lift):
    from modeground.domains.robosuite.cameras import SceneCamera, SceneRenderer

    sim, demos = lift
    demo = demos[0]
    camera = SceneCamera(sim.task, sim.task.feature_names, "image", size=32, workers=1, model_xml=sim.model_xml)
    camera.register(demo.features, demo.states)
    steps = [0, len(demo) // 2, len(demo) - 1]
    images = camera.render(demo.features[steps])
    assert images.shape == (3, 32, 32, 6) and camera.shape == (32, 32, 6) and camera.views == 2
    expected = SceneRenderer(sim.task, "image", 32, sim.model_xml()).render(demo.states[steps])
    assert np.array_equal(images, expected)
    assert not np.array_equal(images[0], images[2])  # the arm has moved
    assert camera.rendered == 3
    camera.render(demo.features[steps])
    assert camera.rendered == 3  # the second time from the cache
    names = sim.task.feature_names
    assert [names[i] for i in camera.proprio_columns] == [
        *(f"robot0_eef_pos[{i}]" for i in range(3)), *(f"robot0_eef_quat[{i}]" for i in range(4)), "gripper_state"]
    assert np.array_equal(camera.proprio(demo.features[steps]), demo.features[steps][:, camera.proprio_columns])
    with pytest.raises(InputError, match="no recorded episode"):
        camera.render(demo.features[:1] + 1.0)


def test_image_runs_refuse_what_they_cannot_do():
    from modeground.domains.robosuite.domain import RobosuiteSettings

    with pytest.raises(InputError, match="--policies"):
        RobosuiteSettings(observations="image", policies=True)
    with pytest.raises(InputError, match="--image-size"):
        RobosuiteSettings(observations="mask", image_size=30)
    with pytest.raises(InputError, match="--observations"):
        RobosuiteSettings(observations="depth")
