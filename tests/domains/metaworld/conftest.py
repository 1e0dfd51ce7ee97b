"""The pick-place environment and two expert demonstrations, shared by the Meta-World tests."""

import pytest


@pytest.fixture(scope="session")
def pick_place():
    pytest.importorskip("metaworld", reason="the [metaworld] extra is not installed")
    from modeground.domains.metaworld.rollouts import expert_demo
    from modeground.domains.metaworld.sim import MetaWorldSim
    from modeground.domains.metaworld.tasks import TASKS

    sim = MetaWorldSim(TASKS["pick-place-v3"])
    demos = [expert_demo(sim, seed) for seed in (0, 1)]
    return sim, demos
