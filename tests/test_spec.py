import numpy as np
import pytest

from modeground.errors import InputError
from modeground.spec import Mode, TaskSpec


def test_chain_matrix_matches_paper_five_modes():
    matrix = TaskSpec.chain(5).feasibility_matrix()
    assert matrix[0].tolist() == [0, 0, -1, -2, -3]
    assert matrix[1].tolist() == [0, 0, 0, -1, -2]
    assert np.all(np.tril(matrix) == 0)
    assert np.all(np.diag(matrix) == 0)


def test_without_reversal_backward_steps_cost_like_forward_skips():
    spec = TaskSpec.chain(3, allow_reversal=False)
    matrix = spec.feasibility_matrix()
    assert matrix[0, 2] == -1
    assert matrix[2, 0] == -2  # unreachable: -(K - 1)
    assert matrix[1, 0] == -2


def test_branching_graph_uses_shortest_path():
    spec = TaskSpec(modes=tuple(Mode(f"m{i}") for i in range(4)), transitions=((0, 1), (1, 3), (0, 2), (2, 3)))
    matrix = spec.feasibility_matrix()
    assert matrix[0, 3] == -1  # 0 -> 1 -> 3
    assert matrix[1, 2] == -1  # 1 -> 0 (reversal) -> 2
    assert matrix[2, 1] == 0  # a reversal


@pytest.mark.parametrize("kwargs, message", [
    (dict(modes=(Mode("a"),), transitions=()), "at least 2"),
    (dict(modes=(Mode("a"), Mode("b")), transitions=((0, 5),)), "0..1"),
    (dict(modes=(Mode("a"), Mode("b"), Mode("c")), transitions=((0, 1),)), "no path"),
    (dict(modes=(Mode("a"), Mode("b")), transitions=((1, 1),)), "self-transition"),
])
def test_invalid_graphs_rejected(kwargs, message):
    with pytest.raises(InputError, match=message):
        TaskSpec(**kwargs)


def test_round_trip_and_matrix_check(tmp_path):
    spec = TaskSpec.chain(4, task="nav", features=("x", "y"))
    path = tmp_path / "spec.json"
    spec.save(path)
    assert TaskSpec.load(path) == spec
    data = spec.to_dict()
    data["feasibility_matrix"][0][3] = 0
    with pytest.raises(InputError, match="feasibility_matrix"):
        TaskSpec.from_dict(data, "spec.json")
