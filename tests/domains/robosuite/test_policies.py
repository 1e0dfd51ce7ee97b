"""Policy rollouts in the simulator: one short episode per policy, paired disturbances,
history-free episodes, and a hand-made drop explained (robosuite extra)."""

from __future__ import annotations

import numpy as np
import pytest

from modeground.domains.robosuite.disturbances import DisturbanceConfig, EpisodeDraw, draw_episode
from modeground.domains.robosuite.policies import Observer, PolicySettings, attractor_space, summarise_cell
from modeground.domains.robosuite.tasks import TASKS
from modeground.policies.action_bc import ActionBC, ActionBCConfig, ModeActionBC
from modeground.policies.bc import BCConfig
from modeground.spec import TaskSpec

pytest.importorskip("robosuite", reason="the [robosuite] extra is not installed")
pytestmark = pytest.mark.robosuite

from modeground.domains.robosuite.rollout import explain, run_episode  # noqa: E402

FAST = ActionBCConfig(bc=BCConfig(hidden=(32, 32), epochs=5, batch_size=256))
LIFT = TASKS["lift"]
NAMES = ["reach", "lift", "hold"]
FEASIBILITY = TaskSpec.chain(3).feasibility_matrix()


class Replay:
    """Plays a demonstration's actions open loop (a policy that always grasps)."""

    name = "replay"

    def __init__(self, actions):
        self.actions = actions

    def reset(self, members, states):
        self.step = 0

    def act(self, index, states):
        self.step += 1
        return self.actions[min(self.step - 1, len(self.actions) - 1)][None]

    def events(self, episode):
        return []


def lift_height(features):
    return (features[:, LIFT.feature_names.index("cube_pos[2]")] > 0.9).astype(np.int64)


def policies(demos):
    states, actions = [d.features for d in demos], [d.actions for d in demos]
    space = attractor_space(LIFT, LIFT.feature_names, ("cube_to_robot0_eef_pos", "robot0_eef_pos", "cube_pos"), "goal")
    return [ActionBC(states, actions, [0], FAST),
            ModeActionBC(lift_height, FEASIBILITY, states, actions, space, [0], FAST)]


def test_each_policy_runs_an_episode_and_every_method_meets_the_same_pushes(lift):
    sim, demos = lift
    draw = EpisodeDraw(0, 5, pushes=((2, (0.0, 0.6, 0.8)), (15, (0.6, 0.0, 0.8))), openings=((8, 5),))
    pushes = []
    for policy in policies(demos):
        record = run_episode(sim, policy, policy.name, "perturbed", draw, 0, 25, DisturbanceConfig())
        assert record.steps == 25 and record.features.shape == (25, len(LIFT.feature_names))
        pushes.append([(e["step"], e["kind"]) for e in record.events if e["kind"] in ("push", "gripper_open")])
    assert pushes[0] == pushes[1] == [(2, "push"), (8, "gripper_open"), (15, "push")]


def test_an_episode_plays_the_same_whatever_ran_before(lift):
    sim, demos = lift
    bc = policies(demos)[0]
    draw = draw_episode(0, 1, 20)
    first = run_episode(sim, bc, "bc", "perturbed", draw, 0, 20, DisturbanceConfig())
    run_episode(sim, bc, "bc", "clean", draw_episode(0, 2, 20), 0, 20, DisturbanceConfig())
    again = run_episode(sim, bc, "bc", "perturbed", draw, 0, 20, DisturbanceConfig())
    np.testing.assert_array_equal(first.features, again.features)


def test_a_drop_lets_the_held_object_fall_and_the_failure_names_the_setback(lift):
    sim, demos = lift
    demo = demos[0]
    sim.reset(demo.attrs["seed"])
    placement = demo.attrs["seed"]
    record = run_episode(sim, Replay(demo.actions), "replay", "drop", EpisodeDraw(0, placement, (), ()), 0,
                         len(demo) + 20, DisturbanceConfig())
    drop = [e["step"] for e in record.events if e["kind"] == "drop"]
    assert len(drop) == 1
    assert record.contact[drop[0]] and not record.contact[-1]
    assert not record.success  # the replay's actions go on as if the cube were still held
    why = explain(record, LIFT, sim.scene, lift_height, FEASIBILITY, NAMES)
    assert why["kind"] == "setback" and (why["true_from"], why["true_to"]) == (1, 0)
    assert why["step"] > drop[0] and "setback lift -> reach" in why["text"]
    cell = summarise_cell([{"seed": 0, "episode": 0, "success": False, "steps": record.steps, "dropped": True,
                            "events": record.events, "failure": why}], 1, 5)
    assert cell["dropped"] == 1 and cell["recovery"] == 0.0 and cell["events"] == {"drop": 1}


def test_the_observer_describes_the_state_for_the_replanning_prompt(lift):
    sim, demos = lift
    text = Observer(LIFT, LIFT.feature_names, sim.scene.table_z)(demos[0].features[0])
    assert text.startswith("the gripper's fingers are 0.04 m apart")
    assert "m above the table" in text and "from the gripper" in text


def test_mode_bars_show_each_steps_mode_so_far_in_its_colour():
    from modeground.domains.robosuite.video import BAR, mode_colours, with_mode_bars

    frames = [np.zeros((8, 10, 3), np.uint8)] * 5
    out = with_mode_bars(frames, np.array([0, 0, 1, 1, 2]), np.array([0, 1, 1, 2, 2]), 3)
    colours = mode_colours(3)
    assert out.shape == (5, 8 + 2 * BAR, 10, 3)
    # frame 4 shows the whole episode: the last columns are step 4 (predicted 2, true 2)
    np.testing.assert_array_equal(out[4, 8, -1], colours[2])
    np.testing.assert_array_equal(out[4, 8, 0], colours[0])
    np.testing.assert_array_equal(out[4, 8 + BAR, 2], colours[1])  # column 2 is step 1: true mode 1
    # frame 0 shows step 0 only; later columns stay white
    assert (out[0, 8:, -1] == 255).all()


def test_a_rendered_episode_is_written_as_a_video(lift, tmp_path):
    import cv2

    from modeground.domains.robosuite.sim import ManipulationSim
    from modeground.domains.robosuite.video import BAR, with_mode_bars, write_video

    _, demos = lift
    sim = ManipulationSim(LIFT, rendering=True)
    frames: list = []
    draw = EpisodeDraw(0, demos[0].attrs["seed"], (), ())
    record = run_episode(sim, Replay(demos[0].actions), "replay", "clean", draw, 0, 6, DisturbanceConfig(), frames)
    assert len(frames) == record.steps == 6 and frames[0].shape == (256, 256, 3) and frames[0].std() > 0
    write_video(tmp_path / "ep.mp4", with_mode_bars(frames, np.zeros(6, int), np.zeros(6, int), 3))
    video = cv2.VideoCapture(str(tmp_path / "ep.mp4"))
    count = int(video.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, first = video.read()
    assert ok and count == 6 and first.shape == (256 + 2 * BAR, 256, 3)


def test_the_rollout_command_plays_a_run_folders_policy_and_writes_its_video(lift, tmp_path):
    import json

    from typer.testing import CliRunner

    from modeground.baselines.kmeans import KMeansSegmenter
    from modeground.cli import app
    from modeground.domains.robosuite.dataset import to_trajectory_set
    from modeground.llm.backends import make_backend
    from modeground.llm.planner import plan_task

    _, demos = lift
    run = tmp_path / "run"
    (run / "model").mkdir(parents=True)
    spec = plan_task(LIFT.description, [n for n, _ in LIFT.features], make_backend("recorded")).spec
    spec.save(run / "spec.json")
    KMeansSegmenter(3).fit(to_trajectory_set(LIFT, demos).select_features(spec.features)).save(run / "model")
    (run / "config.json").write_text(json.dumps({"domain": "robosuite", "domain_settings": {"task": "lift"},
                                                 "seed": 0, "llm": {"backend": "recorded"}}))
    result = CliRunner().invoke(app, ["rollout", "robosuite", "--run", str(run), "--policy", "glide_bc", "--setting",
                                      "drop", "--episodes", "1", "--horizon", "40", "--policy-demos", "2",
                                      "--workers", "1",
                                      "--video", str(tmp_path / "ep.mp4"), "--out", str(tmp_path / "out.json")])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "out.json").read_text())
    assert report["policy"] == "glide_bc" and report["setting"] == "drop" and len(report["episode_results"]) == 1
    assert (tmp_path / "ep.mp4").stat().st_size > 0
    missing = CliRunner().invoke(app, ["rollout", "robosuite", "--run", str(tmp_path)])
    assert missing.exit_code == 2 and "no config.json here" in missing.output


def test_policy_settings_take_the_tasks_conditioning_and_chunk_unless_told():
    lift, can = PolicySettings.for_task("lift").model, PolicySettings.for_task("can").model
    assert (lift.conditioning, lift.chunk) == ("input", 1)
    assert (can.conditioning, can.chunk) == ("split", 5)
    told = PolicySettings.for_task("can", "input", 1, episodes=7)
    assert (told.model.conditioning, told.model.chunk, told.episodes) == ("input", 1, 7)
