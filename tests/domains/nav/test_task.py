import json

import numpy as np
import pytest

from modeground.domains.nav.task import PolygonTask, sequence_success
from modeground.domains.nav.generator import generate_task
from modeground.errors import InputError

from conftest import reference_dir


def test_true_modes_first_covering_polygon_wins(square_task):
    modes = square_task.true_modes(np.array([[1, 1], [2, 1], [3, 1], [5, 1], [7, 1], [4, 2]]))
    assert modes.tolist() == [1, 1, 2, 3, 0, 2]


@pytest.mark.parametrize("sequence, ok", [
    ([0, 1, 2, 3], True),
    ([0, 1, 0, 1, 2, 3], True),       # polygon -> free space is allowed
    ([0, 1, 2, 1, 2, 3], True),       # k -> k-1
    ([0, 1, 2, 0, 1, 2, 3], True),
    ([0, 2, 3], False),               # free space -> polygon 2
    ([0, 1, 3], False),               # polygon 1 -> polygon 3
    ([0, 1, 2, 3, 1, 2, 3], False),   # 3 -> 1
    ([1, 2, 3], False),               # does not start in free space
    ([0, 1, 2], False),               # does not end in the goal
])
def test_success_rule(sequence, ok):
    assert sequence_success(np.array([sequence]), 3)[0] == ok


def test_success_respects_lengths():
    modes = np.array([[0, 1, 2, 3, 0], [0, 1, 2, 3, 0]])
    assert sequence_success(modes, 3, np.array([4, 5])).tolist() == [True, False]


def test_oracle_vectorised_over_trajectories(square_task):
    good = np.stack([np.linspace(-1, 5, 50), np.full(50, 1.0)], axis=1)
    bad = np.stack([np.linspace(-1, 5, 50), np.full(50, 1.0)], axis=1)
    bad[10:] = good[-1]  # teleports from free space into the goal
    assert square_task.success(np.stack([good, bad])).tolist() == [True, False]


@pytest.mark.parametrize("name", ["polygon_2", "polygon_3", "polygon_4"])
def test_oracle_agrees_with_authors_labels(name):
    root = reference_dir(name)
    task = PolygonTask.load(root / "task.json")
    data = np.load(root / "data.npz")
    assert (task.success(data["states"]) == data["success"]).all()


@pytest.mark.parametrize("modes", [3, 4, 5])
def test_generator_makes_valid_chains(modes):
    for seed in range(3):
        task = generate_task(modes, seed)
        assert task.num_modes == modes
        PolygonTask.from_dict(task.to_dict(), "generated")  # passes every file check
        for shape in task.shapes:
            assert shape.bounds[0] >= -8 and shape.bounds[2] <= 8 and shape.bounds[1] >= -8 and shape.bounds[3] <= 8
        for a, b in zip(task.shapes[:-1], task.shapes[1:]):
            assert a.intersection(b).area < 1e-9 and a.intersection(b).length > 1.0
    assert generate_task(modes, 7).to_dict() == generate_task(modes, 7).to_dict()
    assert generate_task(modes, 7).to_dict() != generate_task(modes, 8).to_dict()


def _write(tmp_path, data):
    path = tmp_path / "task.json"
    path.write_text(json.dumps(data))
    return path


GOOD = {"kind": "polygon-nav", "bounds": [[-8, 8], [-8, 8]],
        "polygons": [[[0, 0], [2, 0], [2, 2], [0, 2]], [[2, 0], [4, 0], [4, 2], [2, 2]]]}


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("polygons"), "missing field 'polygons'"),
    (lambda d: d.update(kind="maze"), "field 'kind'"),
    (lambda d: d["polygons"].__setitem__(0, [[0, 0], [2, 0], [1, 1], [2, 2], [0, 2]]), "polygons\\[0\\]' is not convex"),
    (lambda d: d["polygons"].__setitem__(0, [[0, 0], [2, 2], [2, 0], [0, 2]]), "self-intersecting"),
    (lambda d: d["polygons"].__setitem__(1, [[1, 0], [4, 0], [4, 2], [1, 2]]), "overlap"),
    (lambda d: d["polygons"].__setitem__(1, [[3, 0], [4, 0], [4, 2], [3, 2]]), "share no edge"),
    (lambda d: d["polygons"].__setitem__(1, [[2, 0], [4, 0]]), "at least 3"),
    (lambda d: d.update(bounds=[[8, -8], [-8, 8]]), "min < max"),
])
def test_bad_task_files(tmp_path, change, message):
    data = json.loads(json.dumps(GOOD))
    change(data)
    path = _write(tmp_path, data)
    with pytest.raises(InputError, match=message) as err:
        PolygonTask.load(path)
    assert str(path) in str(err.value)


def test_reference_tasks_load_despite_float_edges():
    for name in ("polygon_2", "polygon_3", "polygon_4"):
        PolygonTask.load(reference_dir(name) / "task.json")
