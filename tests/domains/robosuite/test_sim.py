"""The simulator wrapper, scripted demonstrations and perturbed replays (robosuite extra)."""

from __future__ import annotations

import numpy as np
import pytest

from modeground.domains.robosuite.replay import path_of, replay
from modeground.domains.robosuite.tasks import TASKS
from modeground.manipulation.paths import Perturbation, ReplayConfig, release_onset

robosuite = pytest.importorskip("robosuite", reason="the [robosuite] extra is not installed")
pytestmark = pytest.mark.robosuite


from modeground.domains.robosuite.dataset import to_trajectory_set  # noqa: E402
from modeground.domains.robosuite.scripted import SCRIPTS, run_script, scripted_demo  # noqa: E402
from modeground.domains.robosuite.sim import ManipulationSim  # noqa: E402


def test_square_scene_reads_the_peg_top_from_the_model():
    scene = ManipulationSim(TASKS["square"]).scene
    # robosuite 1.5's pegs_arena.xml: the square peg's box is centred 3 cm over the table
    # top (z 0.85 against 0.82) with a half-height of 10 cm
    assert scene.target_top - scene.table_z == pytest.approx(0.13, abs=1e-6)
    assert scene.target_top - scene.target_pos[2] == pytest.approx(0.10, abs=1e-6)


def test_features_match_the_simulator(lift):
    sim, _ = lift
    sim.reset(3)
    row = sim.features()
    names = TASKS["lift"].feature_names
    data = sim.env.sim.data
    eef = data.site_xpos[sim.eef_site]
    cube = data.body_xpos[sim.object_body]
    np.testing.assert_allclose(row[[names.index(f"robot0_eef_pos[{i}]") for i in range(3)]], eef, atol=1e-6)
    np.testing.assert_allclose(row[[names.index(f"cube_to_robot0_eef_pos[{i}]") for i in range(3)]], cube - eef,
                               atol=1e-6)


def test_scripted_demo_succeeds_and_passes_the_modes_in_order(lift):
    sim, demos = lift
    for demo in demos:
        assert demo.success
        modes = demo.true_modes(TASKS["lift"], sim.scene)
        assert modes[0] == 0 and modes[-1] == 2
        assert (np.diff(modes) >= 0).all() and set(modes) == {0, 1, 2}


def test_demo_moves_on_once_the_arm_stops_closing_in():
    """Carrying the can, the controller settles ~2 cm short of the target under its weight:
    the carry must end there, not hover until its step limit."""
    sim = ManipulationSim(TASKS["can"])
    sim.reset(0)
    phases = SCRIPTS["can"](sim, np.random.default_rng(0))
    demo = run_script(sim, phases)
    assert demo.success
    lengths = np.diff([0, *demo.attrs["phase_ends"]])
    for phase, length in zip(phases, lengths):
        if phase.steps is None:
            assert 0 < length < phase.limit, phase.name


def test_perturbations_change_the_outcome_as_expected(lift):
    sim, demos = lift
    path = path_of(TASKS["lift"], demos[0])
    config = ReplayConfig()
    modes = demos[0].true_modes(TASKS["lift"], sim.scene)
    holding = int(np.flatnonzero(modes == 2)[0])  # the cube is up and held
    assert replay(sim, path, Perturbation(), config).success
    far = tuple(path.pos[5] + [0.0, 0.1, 0.05])
    assert replay(sim, path, Perturbation("detour", start=5, end=10, point=far), config).success
    assert replay(sim, path, Perturbation("impulse", start=5, point=far, steps=15), config).success
    opened = Perturbation("gripper", toggle_start=holding, toggle_steps=25)
    dropped = replay(sim, path, opened, config)
    assert not dropped.success  # opening while holding drops the cube
    recorded = to_trajectory_set(TASKS["lift"], [demos[0], dropped])
    assert recorded.perturbations == ("", "gripper release")
    assert recorded.perturbed_steps[1].tolist() == [holding, holding + 25]
    assert not replay(sim, path, Perturbation("stop", start=holding - 20), config).success
    beside = tuple(path.pos[holding] + [0.04, 0.0, 0.0])
    pushed = replay(sim, path, Perturbation("push+release", start=holding, point=beside, steps=20, toggle_steps=25),
                    config)
    assert not pushed.success  # let go of while pushed beside the path: the cube falls
    record = pushed.attrs["perturbation"]
    assert record["toggle_start"] - record["push_began"] == 10  # the toggle begins at the push's peak
    eef = pushed.features[:, [TASKS["lift"].feature_names.index(f"robot0_eef_pos[{i}]") for i in range(3)]]
    assert eef[record["toggle_start"], 0] - eef[record["push_began"], 0] > 0.015  # pushed toward +x
    assert release_onset(pushed)[:2] == ("push release", record["toggle_start"])


def test_a_replay_ends_once_the_task_has_been_done_for_the_hold(lift):
    sim, demos = lift
    path = path_of(TASKS["lift"], demos[0])
    held = replay(sim, path, Perturbation(), ReplayConfig(success_hold=10))
    assert held.success and sim.success()
    full = replay(sim, path, Perturbation(), ReplayConfig(success_hold=None))
    assert full.success and len(full) > len(held) + 10
    np.testing.assert_array_equal(held.states, full.states[:len(held)])

    def done(state) -> bool:
        sim.reset_to(state)
        return sim.success()

    # the check held after each of the last 10 actions (the state after the last is not a row), not before
    assert all(done(state) for state in held.states[-9:])
    assert not done(held.states[-10])


def test_replays_are_reproducible_whatever_ran_before(lift):
    sim, demos = lift
    path = path_of(TASKS["lift"], demos[1])
    detour = Perturbation("detour", start=8, end=20, point=tuple(path.pos[8] + [0.1, 0.0, 0.0]))
    first = replay(sim, path, detour, ReplayConfig())
    scripted_demo(sim, 7)
    again = replay(sim, path, detour, ReplayConfig())
    np.testing.assert_array_equal(first.states, again.states)


def test_gymnasium_env_passes_the_checker_and_replays_a_demo(lift):
    from gymnasium.utils.env_checker import check_env

    from modeground.domains.robosuite.env import ManipulationEnv

    _, demos = lift
    env = ManipulationEnv(TASKS["lift"], max_steps=200)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)  # the placement of the scripted demo of seed 0
    np.testing.assert_allclose(obs, demos[0].features[0], atol=1e-6)
    for action in demos[0].actions:
        obs, reward, terminated, truncated, info = env.step(action)
    assert terminated and reward == 1.0 and info["success"]
