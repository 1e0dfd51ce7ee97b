import numpy as np

from modeground.domains.nav.generator import generate_task
from modeground.domains.nav.render import MARKER_COLOUR, TopDownCamera
from modeground.plots import mode_colors


def test_a_polygon_is_drawn_in_its_mode_colour_at_a_known_point():
    task = generate_task(4, 0)
    camera = TopDownCamera(task, size=64)
    inside = task.polygons[1].mean(0)  # a convex polygon's vertex mean lies inside it
    row, col = np.floor(camera.pixel_of(inside)).astype(int)
    far = np.array([-7.9, -7.9]) if task.true_modes(np.array([-7.9, -7.9])) == 0 else np.array([7.9, 7.9])
    image = camera.render(far[None])[0]  # the marker far from the polygon
    colour = np.rint(np.array(mode_colors(task.num_modes)(task.true_modes(inside))[:3]) * 255)
    assert task.true_modes(inside) == 2
    assert np.array_equal(image[row, col], colour)
    free = np.rint(np.array(mode_colors(task.num_modes)(0)[:3]) * 255)
    assert np.array_equal(image[0, 0], free) or task.true_modes(camera.pixel_centres()[0, 0]) != 0


def test_the_marker_is_drawn_where_the_state_is_to_below_a_pixel():
    task = generate_task(3, 0)
    camera = TopDownCamera(task, size=64)
    states = np.array([[-6.0, 6.0], [-6.1, 6.0], [-6.0, 5.9]])
    images = camera.render(states).astype(float)
    blank = camera.table.astype(float)
    darkness = np.abs(images - blank).sum(-1)  # (3, 64, 64): where the marker changed the table
    rows, cols = np.mgrid[:64, :64] + 0.5
    centroids = np.stack([[(d * rows).sum() / d.sum(), (d * cols).sum() / d.sum()] for d in darkness])
    assert np.allclose(centroids[0], camera.pixel_of(states[0]), atol=0.05)
    # 0.1 units left is 0.4 pixel left; 0.1 down is 0.4 pixel down (rows grow downward)
    assert np.allclose(centroids[1] - centroids[0], [0.0, -0.4], atol=0.05)
    assert np.allclose(centroids[2] - centroids[0], [0.4, 0.0], atol=0.05)
    r, c = np.floor(camera.pixel_of(states[0])).astype(int)
    assert np.allclose(images[0, r, c], MARKER_COLOUR, atol=1)


def test_batches_render_as_single_images_do_and_keep_the_leading_shape():
    task = generate_task(3, 1)
    camera = TopDownCamera(task, size=32)
    states = np.random.default_rng(0).uniform(-8, 8, (2, 5, 2))
    batched = camera.render(states, batch=3)
    assert batched.shape == (2, 5, 32, 32, 3) and batched.dtype == np.uint8
    assert np.array_equal(batched[1, 4], camera.render(states[1, 4][None])[0])
