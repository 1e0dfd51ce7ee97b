"""Manipulation: features, ground-truth modes, perturbed replays, HDF5, resume (robosuite extra)."""

from __future__ import annotations

import json
import re

import h5py
import numpy as np
import pytest

from modeground.domains.robosuite.episode import Episode
from modeground.domains.robosuite.features import feature_matrix, pose_features, quat_multiply, yaw_quat
from modeground.domains.robosuite.modes import ground_truth_modes
from modeground.domains.robosuite.probes import ProbeConfig, plan_push_releases, plan_release_probes
from modeground.domains.robosuite.replay import release_onset
from modeground.domains.robosuite.sim import Scene
from modeground.domains.robosuite.tasks import TASKS
from modeground.errors import InputError

robosuite = pytest.importorskip("robosuite", reason="the [robosuite] extra is not installed")

from modeground.domains.robosuite.dataset import episode_to_trajectory, load_episodes, to_trajectory_set  # noqa: E402
from modeground.domains.robosuite.generate import generate_replays  # noqa: E402
from modeground.domains.robosuite.replay import Path, Perturbation, ReplayConfig, plan_replays, replay  # noqa: E402
from modeground.domains.robosuite.scripted import SCRIPTS, run_script, scripted_demo  # noqa: E402
from modeground.domains.robosuite.sim import ManipulationSim  # noqa: E402
from modeground.domains.robosuite.robomimic import Trajectory, read_trajectories, write_trajectories  # noqa: E402


def test_pose_features_by_hand():
    half = np.sqrt(0.5)
    features = pose_features(
        TASKS["square"], object_pos=np.array([0.1, 0.2, 0.9]), object_quat=np.array([0.0, 0.0, half, half]),
        eef_pos=np.array([0.0, 0.0, 1.0]), eef_quat=np.array([-half, -half, 0.0, 0.0]),
        finger_qpos=np.array([0.03, -0.02]), target_pos=np.array([0.2, 0.1, 0.85]))
    np.testing.assert_allclose(features["nut_to_robot0_eef_pos"], [0.1, 0.2, -0.1], atol=1e-6)
    np.testing.assert_allclose(features["peg_to_robot0_eef_pos"], [0.2, 0.1, -0.15], atol=1e-6)
    # a top-down hand (half a turn about the x-y diagonal) over a nut turned a quarter about z:
    # conj(hand) * nut is half a turn about x, on the sign of the reference hand over a
    # reference nut (both x and y negative, w and z 0)
    np.testing.assert_allclose(features["nut_to_robot0_eef_quat"], [-1, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(features["gripper_state"], [0.05])
    row = feature_matrix(TASKS["square"], features)
    assert row.shape == (len(TASKS["square"].feature_names),)
    assert row[TASKS["square"].feature_names.index("gripper_state")] == pytest.approx(0.05)


def test_quaternion_signs_follow_their_reference():
    down = np.array([-0.6, -0.8, 0.0, 0.0])  # a top-down hand with its w at 0
    eef = pose_features(TASKS["lift"], np.zeros(3), np.array([0, 0, 0.6, -0.8]), np.zeros(3), down, np.zeros(2))
    np.testing.assert_allclose(eef["robot0_eef_quat"], [0.6, 0.8, 0, 0])
    np.testing.assert_allclose(eef["cube_quat"], [0, 0, -0.6, 0.8])


def test_quaternion_signs_hold_still_through_the_usual_poses():
    """A nut squared to its peg at a yaw of 180 degrees, and a top-down hand holding it,
    sway by a hundredth of a radian: neither feature may jump to the other sign."""
    features = [pose_features(TASKS["square"], np.zeros(3), yaw_quat(np.pi + sway), np.zeros(3),
                              quat_multiply(yaw_quat(np.pi / 2 + sway), np.array([1.0, 0, 0, 0])),
                              np.zeros(2), np.zeros(3)) for sway in (-0.01, 0.01)]
    for name in ("nut_quat", "nut_to_robot0_eef_quat", "robot0_eef_quat"):
        assert np.abs(features[0][name] - features[1][name]).max() < 0.02, name


def test_quat_multiply_composes_rotations():
    quarter = np.array([0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(quat_multiply(quarter, quarter), [0, 0, 1, 0], atol=1e-12)


def test_ground_truth_rules_follow_events_in_order():
    scene = Scene(table_z=0.8)
    contact = np.array([0, 0, 1, 1, 0, 0, 0], bool)
    z = np.array([0.82, 0.82, 0.82, 0.83, 0.835, 0.9, 0.81])
    modes = ground_truth_modes(TASKS["lift"], scene, contact, np.c_[np.zeros((7, 2)), z])
    # contact at step 2, above 4 cm from step 5; later events never move a mode back
    assert modes.tolist() == [0, 0, 1, 1, 1, 2, 2]


def test_square_lowered_begins_as_the_nut_passes_the_peg_top():
    """Aligned within the success radius, then lowered once the nut's centre is below the
    peg's top face (not below a height of its own over the table)."""
    scene = Scene(table_z=0.82, target_pos=np.array([0.23, 0.1, 0.85]), target_top=0.95)
    contact = np.array([0, 1, 1, 1, 1, 1, 1], bool)
    xy = np.array([[0, 0], [0, 0], [0.15, 0.1], [0.22, 0.1], [0.23, 0.1], [0.23, 0.1], [0.23, 0.1]])
    z = np.array([0.83, 0.83, 1.05, 0.97, 0.96, 0.94, 0.90])
    modes = ground_truth_modes(TASKS["square"], scene, contact, np.c_[xy, z])
    # within 3 cm from step 3; the centre below 0.95 from step 5, though 12 cm over the table there
    assert modes.tolist() == [0, 1, 1, 2, 2, 3, 3]


def _toggled(gripper: list[float], **perturbation) -> Episode:
    """An episode whose commands (the last action column) are ``gripper``, toggle included."""
    n = len(gripper)
    actions = np.c_[np.zeros((n, 6)), gripper].astype(np.float32)
    return Episode(np.zeros((n, 2), np.float32), actions, np.zeros((n, 3)), np.zeros(n, bool), np.zeros((n, 3)),
                   True, {"perturbation": perturbation})


def test_release_onset_is_a_toggle_that_lets_go_of_a_gripped_object():
    closed, opened = 1.0, -1.0
    # 12 steps closed, then the toggle opens it for 5 steps (the command sent is "open")
    held = _toggled([opened] * 3 + [closed] * 12 + [opened] * 5 + [closed] * 3,
                    kind="gripper", toggle_start=15, toggle_steps=5)
    assert release_onset(held) == ("gripper release", 15, 20)
    # toggled only 6 steps after the demonstration began closing: nothing was gripped yet
    early = _toggled([opened] * 9 + [closed] * 6 + [opened] * 5, kind="gripper", toggle_start=15, toggle_steps=8)
    assert release_onset(early) == ("", 0, 0)
    # a toggle that closes an open gripper, one mixed with a detour, one after the replay ended
    assert release_onset(_toggled([opened] * 5 + [closed] * 5, kind="gripper", toggle_start=5, toggle_steps=5))[0] == ""
    assert release_onset(_toggled([closed] * 12 + [opened] * 3, kind="detour+gripper", toggle_start=12,
                                  toggle_steps=3))[0] == ""
    assert release_onset(_toggled([closed] * 12, kind="gripper", toggle_start=12, toggle_steps=3))[0] == ""
    assert release_onset(_toggled([closed] * 12)) == ("", 0, 0)  # a demonstration
    # a push+release lets go at its toggle, and must have held from before the push through it
    pushed = _toggled([opened] * 3 + [closed] * 16 + [opened] * 6, kind="push+release", push_began=14,
                      toggle_start=19, toggle_steps=6)
    assert release_onset(pushed) == ("push release", 19, 25)
    assert release_onset(_toggled([opened] * 8 + [closed] * 11 + [opened] * 6, kind="push+release",
                                  push_began=14, toggle_start=19, toggle_steps=6))[0] == ""
    assert release_onset(_toggled([closed] * 12 + [opened] * 8, kind="push+release", push_began=12,
                                  toggle_start=16, toggle_steps=4))[0] == ""  # the peak came after the demo let go


def test_push_release_is_planned_beside_the_path_at_its_own_height():
    steps = 60
    path = Path(np.c_[np.linspace(0, 0.3, steps), np.zeros(steps), np.full(steps, 0.9)],
                      np.repeat(np.eye(3)[None], steps, 0), np.ones(steps), np.zeros(4))
    config = ReplayConfig(kinds=("push+release",))
    plan = plan_replays([path], 50, table_z=0.8, config=config)
    for _, p in plan:
        offset = np.subtract(p.point, path.pos[p.start])
        assert p.kind == "push+release" and 1 <= p.start < steps - 2 and p.toggle_start == -1
        assert offset[2] == 0 and config.push_range[0] <= np.hypot(*offset[:2]) <= config.push_range[1]
        assert config.impulse_steps[0] <= p.steps < config.impulse_steps[1]
        assert config.gripper_steps[0] <= p.toggle_steps < config.gripper_steps[1]
    angles = [np.arctan2(p.point[1], p.point[0] - path.pos[p.start, 0]) for _, p in plan]
    assert np.ptp(angles) > np.pi  # every direction


def test_release_probes_sit_around_the_mode_changes_made_while_holding():
    from modeground.domains.robosuite.replay import Path

    opened, closed = -1.0, 1.0
    gripper = [opened] * 20 + [closed] * 61 + [opened] * 19  # closed at steps 20..80: held from 30
    path = Path(np.zeros((100, 3)), np.tile(np.eye(3), (100, 1, 1)), np.array(gripper), np.zeros(4))
    never = Path(np.zeros((60, 3)), np.tile(np.eye(3), (60, 1, 1)), np.full(60, opened), np.zeros(4))
    modes = np.full((2, 100), 3)  # the second path's steps past its 60 are padding
    modes[0, :10], modes[0, 10:50], modes[0, 50:85] = 0, 1, 2  # the changes at 10 and 85 fall outside the hold
    modes[1, :30], modes[1, 30:60] = 0, 1
    config = ProbeConfig(rounds=1, per_boundary=40, half_width=15)
    plan = plan_release_probes([path, never], modes, config, (5, 30), seed=0)
    assert len(plan) == 40 and {demo for demo, _ in plan} == {0}
    starts = np.array([probe.toggle_start for _, probe in plan])
    assert starts.min() >= 35 and starts.max() <= 65 and len(set(starts)) > 10
    assert all(probe.kind == "gripper" and 5 <= probe.toggle_steps < 30 for _, probe in plan)
    assert plan == plan_release_probes([path, never], modes, config, (5, 30), seed=0)
    assert plan != plan_release_probes([path, never], modes, config, (5, 30), seed=1)
    # a change two steps into the hold: the probes before it are clipped to the hold, and
    # every probe is a release as the outcome loss reads it
    modes[0, :32], modes[0, 32:] = 1, 2
    near_start = plan_release_probes([path], modes[:1], config, (5, 30), seed=2)
    assert min(probe.toggle_start for _, probe in near_start) == 30
    for _, probe in near_start:
        commands = list(gripper)
        commands[probe.toggle_start:probe.toggle_start + probe.toggle_steps] = [opened] * probe.toggle_steps
        replayed = _toggled(commands, kind="gripper", toggle_start=probe.toggle_start, toggle_steps=probe.toggle_steps)
        assert release_onset(replayed)[:2] == ("gripper release", probe.toggle_start)


def test_push_releases_sit_at_the_end_of_each_hold():
    opened, closed = -1.0, 1.0
    gripper = [opened] * 20 + [closed] * 61 + [opened] * 19  # closed at steps 20..80: held from 30
    path = Path(np.zeros((100, 3)), np.tile(np.eye(3), (100, 1, 1)), np.array(gripper), np.zeros(4))
    never = Path(np.zeros((60, 3)), np.tile(np.eye(3), (60, 1, 1)), np.full(60, opened), np.zeros(4))
    short = Path(np.zeros((50, 3)), np.tile(np.eye(3), (50, 1, 1)), np.array([opened] * 5 + [closed] * 20 + [opened] * 25),
                 np.zeros(4))  # held from 15 to 24: a window longer than the hold is clipped to it
    config, replay_config = ProbeConfig(push_releases=30, push_window=20), ReplayConfig()
    plan = plan_push_releases([path, never, short], config, replay_config, seed=0)
    assert [demo for demo, _ in plan] == [0] * 30 + [2] * 30
    starts = {demo: np.array([p.start for d, p in plan if d == demo]) for demo in (0, 2)}
    assert starts[0].min() >= 60 and starts[0].max() <= 80 and len(set(starts[0])) > 10
    assert starts[2].min() >= 15 and starts[2].max() <= 24
    assert all(p.kind == "push+release" and p.toggle_start == -1 for _, p in plan)
    assert plan == plan_push_releases([path, never, short], config, replay_config, seed=0)
    assert plan != plan_push_releases([path, never, short], config, replay_config, seed=1)


@pytest.fixture(scope="module")
def lift():
    sim = ManipulationSim(TASKS["lift"])
    demos = [scripted_demo(sim, seed) for seed in (0, 1)]
    return sim, demos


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
    path = Path.of(TASKS["lift"], demos[0])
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
    path = Path.of(TASKS["lift"], demos[0])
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
    path = Path.of(TASKS["lift"], demos[1])
    detour = Perturbation("detour", start=8, end=20, point=tuple(path.pos[8] + [0.1, 0.0, 0.0]))
    first = replay(sim, path, detour, ReplayConfig())
    scripted_demo(sim, 7)
    again = replay(sim, path, detour, ReplayConfig())
    np.testing.assert_array_equal(first.states, again.states)


# Lift's success check holds while the cube is held up, so a replay that ends at success ends
# before a release late in the hold; the probe stages are tested on replays that run to the
# path's end (the ending is tested above)
RUN_TO_THE_END = ReplayConfig(success_hold=None)


def test_a_probe_round_replays_releases_at_the_classifier_boundaries(lift, tmp_path, monkeypatch):
    from modeground import pipeline_manipulation as pipeline
    from modeground.domains.robosuite.dataset import true_modes
    from modeground.llm.planner import LLMConfig

    sim, demos = lift
    truth = true_modes(sim.task, sim.scene, demos)
    trained_on = []

    class AppendixModes:  # a classifier that has learnt the appendix's modes
        def predict(self, states):
            assert states.shape[:2] == truth.shape
            return truth

    def fit(spec, data, config, out, **_):
        trained_on.append(len(data))
        return AppendixModes(), {}

    monkeypatch.setattr(pipeline, "fit_grounding", fit)
    config = pipeline.ManipulationRunConfig(task="lift", demos=2, replays=0, workers=1, replay=RUN_TO_THE_END,
                                            probes=ProbeConfig(rounds=1, per_boundary=2))
    spec = pipeline.plan_manipulation(sim.task, LLMConfig()).spec
    log = pipeline.StageLog(tmp_path / "stages.json")
    probes = pipeline._probes(sim, spec, demos, [], config, tmp_path, log, None)
    plan = plan_release_probes([Path.of(sim.task, d) for d in demos], truth, config.probes,
                               config.replay.gripper_steps, seed=(0, 1))
    assert trained_on == [2] and len(probes) == len(plan) >= 4  # the lift, at least, begins while held
    for (demo, probe), episode in zip(plan, probes):
        assert release_onset(episode)[:2] == ("gripper release", probe.toggle_start)
        assert len(episode) >= len(demos[demo])
    assert log.get("probes 1") > 0 and (tmp_path / "probes" / "round_1.hdf5").is_file()
    again = pipeline._probes(sim, spec, demos, [], config, tmp_path, log, None)  # read back, not retrained
    assert trained_on == [2] and [e.success for e in again] == [e.success for e in probes]


def test_push_release_stage_replays_releases_at_the_end_of_the_hold(lift, tmp_path, monkeypatch):
    from modeground import pipeline_manipulation as pipeline

    sim, demos = lift
    config = pipeline.ManipulationRunConfig(task="lift", demos=2, replays=0, workers=1, replay=RUN_TO_THE_END,
                                            probes=ProbeConfig(push_releases=2))
    log = pipeline.StageLog(tmp_path / "stages.json")
    pushes = pipeline._push_releases(sim, demos, config, tmp_path, log, None)
    assert len(pushes) == 4 and log.get("push releases") > 0 and (tmp_path / "probes" / "push.hdf5").is_file()
    for episode in pushes:
        kind, start, _ = release_onset(episode)
        assert kind == "push release"
        assert start >= len(demos[0]) // 2  # the end of the hold, not its start
    monkeypatch.setattr(pipeline, "_replay_stage", None)  # read back, not replayed
    again = pipeline._push_releases(sim, demos, config, tmp_path, log, None)
    assert [len(e) for e in again] == [len(e) for e in pushes]
    none = pipeline.ManipulationRunConfig(task="lift", demos=2, replays=0, workers=1)
    assert pipeline._push_releases(sim, demos, none, tmp_path / "other", log, None) == []


def test_folders_from_before_a_probe_setting_resume_as_without_it(tmp_path):
    from modeground import pipeline_manipulation as pipeline

    (tmp_path / "model").mkdir()  # trained when probes had only these settings
    (tmp_path / "config.json").write_text(json.dumps({"probes": {"rounds": 0, "per_boundary": 3, "half_width": 15}}))
    pipeline._check_probe_settings(tmp_path, pipeline.ManipulationRunConfig())
    with pytest.raises(InputError, match="other probe settings"):
        pipeline._check_probe_settings(tmp_path, pipeline.ManipulationRunConfig(probes=ProbeConfig(push_releases=1)))
    with pytest.raises(InputError, match="other probe settings"):  # Square's default has push releases
        pipeline._check_probe_settings(tmp_path, pipeline.ManipulationRunConfig.for_task("square"))


def test_replays_made_before_they_ended_at_success_are_not_read_back_as_if_they_had(tmp_path):
    from dataclasses import asdict

    from modeground import pipeline_manipulation as pipeline

    before = {k: v for k, v in asdict(ReplayConfig()).items() if k != "success_hold"}
    (tmp_path / "config.json").write_text(json.dumps({"replay": before}))
    pipeline._check_replay_settings(tmp_path, pipeline.ManipulationRunConfig())  # no replays here yet
    (tmp_path / "replays.hdf5").touch()
    with pytest.raises(InputError, match="other replay settings"):
        pipeline._check_replay_settings(tmp_path, pipeline.ManipulationRunConfig())
    pipeline._check_replay_settings(tmp_path, pipeline.ManipulationRunConfig(replay=ReplayConfig(success_hold=None)))


def test_push_releases_and_their_outcome_weight_are_on_by_default_for_square_alone():
    from modeground import pipeline_manipulation as pipeline

    for task, push, outcome in (("square", 8, 3.0), ("can", 0, 1.0), ("lift", 0, 1.0)):
        config = pipeline.ManipulationRunConfig.for_task(task, seed=4)
        assert (config.probes.push_releases, config.train.weights.outcome, config.train.seed) == (push, outcome, 4)
    assert pipeline.ManipulationRunConfig.for_task("lift") == pipeline.ManipulationRunConfig()
    asked = pipeline.ManipulationRunConfig.for_task("can", push_releases=2, probes=ProbeConfig(rounds=1))
    assert (asked.probes.push_releases, asked.probes.rounds, asked.train.weights.outcome) == (2, 1, 3.0)
    off = pipeline.ManipulationRunConfig.for_task("square", push_releases=0)
    assert (off.probes.push_releases, off.train.weights.outcome) == (0, 1.0)


def test_hdf5_round_trip_reads_like_robomimic(lift, tmp_path):
    sim, demos = lift
    task = TASKS["lift"]
    write_trajectories(tmp_path / "demos.hdf5", [episode_to_trajectory(task, d, sim.model_xml()) for d in demos],
                       sim.env_args())
    with h5py.File(tmp_path / "demos.hdf5", "r") as f:  # what a robomimic reader looks at
        assert sorted(f["data"].keys()) == ["demo_0", "demo_1"]
        assert f["data"].attrs["total"] == sum(len(d) for d in demos)
        group = f["data/demo_1"]
        assert group.attrs["num_samples"] == len(demos[1])
        assert group["obs/cube_pos"].shape == (len(demos[1]), 3)
        assert group["actions"].shape == (len(demos[1]), 7)
        assert group["dones"][-1] == 1 and group.attrs["success"]
        assert "<mujoco" in group.attrs["model_file"]
    loaded = load_episodes(task, tmp_path / "demos.hdf5")
    np.testing.assert_array_equal(loaded[1].features, demos[1].features)
    # quaternions written with the other sign (as earlier versions wrote objects' at w < 0) read as ours
    flipped = [episode_to_trajectory(task, d, sim.model_xml()) for d in demos]
    for trajectory in flipped:
        for name in ("cube_quat", "cube_to_robot0_eef_quat", "robot0_eef_quat"):
            trajectory.obs[name] = -trajectory.obs[name]
    write_trajectories(tmp_path / "flipped.hdf5", flipped, sim.env_args())
    np.testing.assert_array_equal(load_episodes(task, tmp_path / "flipped.hdf5")[1].features, demos[1].features)
    # a file with robosuite's own obs keys only, as robomimic writes: features and contacts
    # are recomputed from the states
    bare = [Trajectory({"robot0_eef_pos": d.features[:, :3]}, d.actions, d.states) for d in demos]
    write_trajectories(tmp_path / "ph.hdf5", bare, sim.env_args())
    with pytest.raises(InputError, match="needs the simulator"):
        load_episodes(task, tmp_path / "ph.hdf5")
    recomputed = load_episodes(task, tmp_path / "ph.hdf5", sim)
    np.testing.assert_allclose(recomputed[1].features, demos[1].features, atol=1e-5)
    np.testing.assert_array_equal(recomputed[1].contact, demos[1].contact)
    assert recomputed[1].success  # robomimic's files hold successful demonstrations
    data = to_trajectory_set(task, loaded)
    assert data.lengths.tolist() == [len(d) for d in demos]


def test_states_are_recomputed_in_the_model_their_file_names(lift, tmp_path):
    """robomimic's demonstrations each carry the MJCF their states belong to (Lift draws its
    cube's size per model): recomputing features loads it, and a broken one is refused.
    Each simulator names its own model, though MuJoCo saves the last one parsed anywhere."""
    sim, demos = lift
    task = TASKS["lift"]
    ManipulationSim(TASKS["square"])  # MuJoCo's "last parsed model" is now the square's
    larger, count = re.subn(r'(name="cube_g0(?:_vis)?" size=)"[^"]*"', r'\1"0.03 0.03 0.03"', sim.model_xml())
    assert count == 2  # the cube's collision and visual geoms
    bare = [Trajectory({}, d.actions, d.states, model_file=larger) for d in demos]
    write_trajectories(tmp_path / "ph.hdf5", bare, sim.env_args())
    other = ManipulationSim(task)
    recomputed = load_episodes(task, tmp_path / "ph.hdf5", other)
    cube = other.env.sim.model.geom_name2id("cube_g0")
    np.testing.assert_allclose(other.env.sim.model.geom_size[cube], [0.03, 0.03, 0.03])
    np.testing.assert_allclose(recomputed[1].features, demos[1].features, atol=1e-5)  # poses come from the states
    # the larger cube is touched before the fingers reach the original's faces
    assert recomputed[1].contact.sum() > demos[1].contact.sum()
    bare[1].model_file = "<mujoco><worldbody><geom type='nonsense'/></worldbody></mujoco>"
    write_trajectories(tmp_path / "broken.hdf5", bare, sim.env_args())
    with pytest.raises(InputError, match=r"demo_1.*'model_file' does not load"):
        load_episodes(task, tmp_path / "broken.hdf5", other)


def test_interrupted_generation_resumes_to_the_same_file(lift, tmp_path):
    sim, demos = lift
    config = ReplayConfig(kinds=("detour", "gripper", "stop"), seed=3)
    whole = generate_replays(sim, demos, tmp_path / "a.hdf5", 5, config, workers=1, chunk=2)
    seen = []

    def interrupt(_episode):
        seen.append(1)
        if len(seen) == 3:  # the first part (2 replays) is on disk, the second is not
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate_replays(sim, demos, tmp_path / "b.hdf5", 5, config, workers=1, chunk=2, progress=interrupt)
    assert sorted(p.name for p in (tmp_path / "b.hdf5.parts").iterdir()) == ["manifest.json", "part_00000.hdf5"]
    resumed = generate_replays(sim, demos, tmp_path / "b.hdf5", 5, config, workers=1, chunk=2)
    assert (tmp_path / "a.hdf5").read_bytes() == (tmp_path / "b.hdf5").read_bytes()
    assert [e.success for e in resumed] == [e.success for e in whole]
    trajectories, env_args = read_trajectories(tmp_path / "b.hdf5")
    assert env_args["env_name"] == "Lift" and len(trajectories) == 5
    assert {t.info["perturbation"]["kind"] for t in trajectories} <= {"detour", "gripper", "stop"}


def test_run_robosuite_end_to_end_and_rerun(tmp_path):
    from typer.testing import CliRunner

    from modeground.cli import app

    runner = CliRunner()
    args = ["run", "robosuite", "--task", "lift", "--demos", "2", "--replays", "4", "--workers", "1",
            "--epochs", "3", "--hypotheses", "2", "--push-releases", "1", "--out", str(tmp_path / "run")]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert 0.0 <= results["mode_accuracy"] <= 1.0
    assert set(results["ablations"]) == {"no_outcome_loss", "no_dynamics", "no_dynamics_state", "no_prediction_losses",
                                         "no_feature_selection", "kmeans"}
    assert results["replays"] == 4 and results["demos"] == 2 and results["push_releases"] == 2
    for name in ("demos.hdf5", "replays.hdf5", "spec.json", "segmentation.png", "model/model.safetensors"):
        assert (tmp_path / "run" / name).is_file(), name
    training_states = lambda: {p: p.read_bytes() for p in (tmp_path / "run" / "model").rglob("train_state.json")}
    states = training_states()
    assert len(states) == 2  # one per restart, the default for manipulation
    again = runner.invoke(app, args)  # picks up demos, replays and models
    assert again.exit_code == 0, again.output
    rerun = json.loads((tmp_path / "run" / "results.json").read_text())
    assert rerun["mode_accuracy"] == results["mode_accuracy"]
    assert training_states() == states  # not trained again
    # the times and attempts of the work found done are those it took, not those of reading it back
    for key in ("demo_seconds", "demo_attempts", "replay_seconds"):
        assert rerun[key] == results[key] and results[key] > 0, key
    assert rerun["train_seconds"] == pytest.approx(results["train_seconds"], abs=0.05)
    other = runner.invoke(app, [*args[:7], "5", *args[8:]])
    assert other.exit_code == 2 and "holds 4 replays" in other.output
    probed = runner.invoke(app, [*args, "--probe-rounds", "1"])  # the models here saw no probes
    assert probed.exit_code == 2 and "other probe settings" in probed.output
    pushed = runner.invoke(app, [*args[:-4], *args[-2:]])  # they saw push releases, which Lift's default has not
    assert pushed.exit_code == 2 and "other probe settings" in pushed.output
    assert training_states() == states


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
