from pathlib import Path

import numpy as np
import pytest

from modeground.domains.nav.task import PolygonTask
from modeground.domains.nav.demos import scripted_demos
from modeground.domains.nav.domain import augment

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


@pytest.fixture(scope="session")
def small_problem():
    """Two 4 x 4 squares side by side (3 modes), 4 demos, 150 + 150 labelled replays."""
    polygons = [[[-1, -3], [3, -3], [3, 1], [-1, 1]], [[3, -3], [7, -3], [7, 1], [3, 1]]]
    task = PolygonTask(np.array([[-8, 8], [-8, 8]]), [np.array(p, float) for p in polygons])
    demos = scripted_demos(task, 4, seed=0)
    data, _ = augment(task, demos, 150, 150, seed=0)
    return task, demos, data


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory):
    """A finished 2D run folder (3 modes, 4 demos, 150 + 150 replays, a short training):
    what the report and the exporters read."""
    from dataclasses import replace

    from modeground.config import ReplayBudget
    from modeground.domains.nav.domain import NavDomain
    from modeground.domains.nav.generator import generate_task
    from modeground.run import run

    base = NavDomain.run_config(1)
    budget = ReplayBudget(successes=150, failures=150)
    config = replace(base, demos=4, replays=budget, test=ReplayBudget(successes=30, failures=30),
                     probes=replace(base.probes, rounds=0),
                     train=replace(base.train, hypotheses=2, race_epochs=2, epochs=4, anneal_epochs=2, warmup_epochs=1,
                                       min_updates=0))
    out = tmp_path_factory.mktemp("finished") / "run"
    run(NavDomain(generate_task(3, 1)), config, out)
    return out
