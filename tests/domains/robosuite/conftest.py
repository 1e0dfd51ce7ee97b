"""The simulator and two scripted Lift demonstrations, shared by the robosuite tests."""

import pytest


@pytest.fixture(scope="session")
def lift():
    pytest.importorskip("robosuite", reason="the [robosuite] extra is not installed")
    from modeground.domains.robosuite.scripted import scripted_demo
    from modeground.domains.robosuite.sim import ManipulationSim
    from modeground.domains.robosuite.tasks import TASKS

    sim = ManipulationSim(TASKS["lift"])
    demos = [scripted_demo(sim, seed) for seed in (0, 1)]
    return sim, demos
