from pathlib import Path

import numpy as np
import pytest

from modeground.envs.polygon import PolygonTask

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "glide-official"


@pytest.fixture
def square_task() -> PolygonTask:
    """Three unit-ish squares in a row along x: modes 1, 2, 3 (goal)."""
    polygons = [[[0, 0], [2, 0], [2, 2], [0, 2]], [[2, 0], [4, 0], [4, 2], [2, 2]], [[4, 0], [6, 0], [6, 2], [4, 2]]]
    return PolygonTask(np.array([[-8, 8], [-8, 8]]), [np.array(p, float) for p in polygons])


def reference_dir(name: str) -> Path:
    path = REFERENCE / name
    if not path.is_dir():
        pytest.skip(f"reference data not found at {path}")
    return path
