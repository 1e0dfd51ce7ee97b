"""robosuite through the one run loop: its stages, its defaults, resume and the settings check."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import modeground.run as run_module
from modeground.config import RunConfig
from modeground.domains.robosuite.domain import ABLATIONS, RobosuiteDomain, RobosuiteSettings
from modeground.domains.robosuite.replay import path_of
from modeground.errors import InputError
from modeground.execute import Executor, replay_to_file
from modeground.grounding.fit import Grounding
from modeground.manipulation.paths import ReplayConfig, perturbation_span, release_onset
from modeground.manipulation.probes import ProbeConfig, plan_release_probes
from modeground.run import RunState, StageLog, check_run_folder, plan, run_settings, stream
from modeground.segmented import SegmentedDemos

# Lift's success check holds while the cube is held up, so a replay that ends at success ends
# before a release late in the hold; the probe stages are tested on replays that run to the
# path's end (the ending is tested in test_sim)
RUN_TO_THE_END = ReplayConfig(success_hold=None)


def _state(domain, demos, out, config=RunConfig(demos=2, workers=1)) -> RunState:
    spec, _ = plan(domain, config)
    state = RunState(domain, config, out, spec, StageLog(out / "stages.json"), Executor(1), demos=demos)
    state.data = domain.trajectories(demos)
    return state


def _with_sim(lift, settings: RobosuiteSettings) -> RobosuiteDomain:
    domain = RobosuiteDomain(settings)
    domain._sim = lift[0]  # the fixture's simulator, not a new one
    return domain


@pytest.mark.robosuite
def test_a_probe_round_replays_releases_at_the_classifier_boundaries(lift, tmp_path, monkeypatch):
    from modeground.domains.robosuite.dataset import true_modes

    sim, demos = lift
    truth = true_modes(sim.task, sim.scene, demos)
    trained_on = []

    class AppendixModes:  # a classifier that has learnt the appendix's modes
        def predict(self, states):
            assert states.shape[:2] == truth.shape
            return truth

    def fit(spec, data, config, out, **_):
        trained_on.append(len(data))
        return Grounding(AppendixModes(), spec, data.feature_names, data.feature_names), {}

    monkeypatch.setattr(run_module, "fit_grounding", fit)
    domain = _with_sim(lift, RobosuiteSettings(replay=RUN_TO_THE_END, probes=ProbeConfig(per_boundary=2)))
    config = RunConfig(demos=2, workers=1, probes=replace(RunConfig().probes, rounds=1))
    state = _state(domain, demos, tmp_path, config)
    run_module._retrain_rounds(state)
    probes = domain.load_records(tmp_path / "probes" / "round_1.hdf5")
    planned = plan_release_probes([path_of(sim.task, d) for d in demos], truth, domain.config.probes,
                                  RUN_TO_THE_END.gripper_steps, seed=stream(0, "probes", 1))
    assert trained_on == [2] and len(probes) == len(planned) >= 4  # the lift, at least, begins while held
    for (demo, probe), episode in zip(planned, probes):  # the round replays its plan, in order
        assert episode.attrs["perturbation"] == probe.to_dict()
        assert len(episode) >= len(demos[demo])
    # most let go of the cube; a toggle planned just after the demonstration's grasp can come
    # before the replay's own (a replay lags its demonstration), and is then no release
    releases = [release_onset(e)[:2] == ("gripper release", p.toggle_start) for (_, p), e in zip(planned, probes)]
    assert sum(releases) > len(releases) / 2
    assert state.log.get("probes 1") > 0 and state.results["probes"] == len(probes)
    again = _state(domain, demos, tmp_path, config)
    run_module._retrain_rounds(again)  # read back, not retrained
    assert trained_on == [2] and len(again.data) == 2 + len(probes)


@pytest.mark.robosuite
def test_push_release_stage_replays_releases_at_the_end_of_the_hold(lift, tmp_path, monkeypatch):
    sim, demos = lift
    domain = _with_sim(lift, RobosuiteSettings(replay=RUN_TO_THE_END, probes=ProbeConfig(push_releases=2)))
    state = _state(domain, demos, tmp_path)
    run_module._aimed_replays(state)
    pushes = domain.load_records(tmp_path / "probes" / "push_release.hdf5")
    assert len(pushes) == 4 and state.results["push_releases"] == 4 and state.log.get("push_release") > 0
    assert len(state.data) == 2 + 4  # trained on with the replays
    for episode in pushes:
        kind, start, _ = release_onset(episode)
        assert kind == "push release"
        assert start >= len(demos[0]) // 2  # the end of the hold, not its start
    monkeypatch.setattr(run_module, "replay_to_file", None)  # read back, not replayed
    again = _state(domain, demos, tmp_path)
    run_module._aimed_replays(again)
    assert again.results["push_releases"] == 4
    none = _with_sim(lift, RobosuiteSettings())
    assert none.aimed_replays(demos, 0) == {}
    assert len(domain.aimed_replays(demos, 0, limit=3)["push_release"]) == 2  # a budget's limit: 1 per demo
    assert domain.aimed_replays(demos, 0, limit=1) == {}


@pytest.mark.robosuite
def test_replays_aimed_by_uncertainty_act_where_the_demonstrations_are_unsure(lift):

    sim, demos = lift
    domain = _with_sim(lift, RobosuiteSettings())
    unsure = np.arange(30, 34)  # the classifier is unsure of these steps of each demonstration alone

    def uncertainty(states):
        return np.isin(np.arange(states.shape[1]), unsure).astype(np.float32)[None].repeat(len(states), 0)

    def covers(p):
        first, last = perturbation_span(p)
        return first <= unsure[-1] and last >= unsure[0]

    draw = domain.uncertain_replays(uncertainty, None, demos)
    aimed, uniform = draw(30, np.random.default_rng(0)), domain.draw_replays(demos, 30, np.random.default_rng(0))
    share = [np.mean([covers(p) for _, p in plan]) for plan in (aimed, uniform)]
    assert len(aimed) == 30 and share[0] > 0.9 > share[1] + 0.3


def test_push_releases_and_their_outcome_weight_are_on_by_default_for_square_alone():
    for task, push, outcome in (("square", 8, 3.0), ("can", 0, 1.0), ("lift", 0, 1.0)):
        settings, config = RobosuiteSettings.for_task(task), RobosuiteDomain.run_config(task, seed=4)
        assert (settings.probes.push_releases, config.train.weights.outcome, config.train.seed) == (push, outcome, 4)
    assert RobosuiteSettings.for_task("lift") == RobosuiteSettings()
    asked = RobosuiteSettings.for_task("can", push_releases=2, probes=ProbeConfig(per_boundary=5))
    assert (asked.probes.push_releases, asked.probes.per_boundary) == (2, 5)
    assert RobosuiteDomain.run_config("can", push_releases=2).train.weights.outcome == 3.0
    assert RobosuiteDomain.run_config("square", push_releases=0).train.weights.outcome == 1.0
    assert RobosuiteDomain.run_config("lift").ablations == ABLATIONS


def test_image_runs_freeze_a_keypoint_encoder_on_the_state_schedule_unless_trained_end_to_end():
    state = RobosuiteDomain.run_config("lift").train
    for observations in ("image", "mask"):
        keypoints = RobosuiteDomain.run_config("lift", observations=observations).train
        assert keypoints.image_encoder == "keypoints"
        assert (keypoints.epochs, keypoints.race_epochs, keypoints.restarts) == (state.epochs, state.race_epochs, 2)
        end_to_end = RobosuiteDomain.run_config("lift", observations=observations, image_encoder="end-to-end").train
        assert (end_to_end.epochs, end_to_end.race_epochs, end_to_end.anneal_epochs, end_to_end.restarts) == \
            (100, 15, 15, 1)
    assert RobosuiteDomain.run_config("lift", image_encoder="end-to-end").train == state  # states have no encoder
    with pytest.raises(InputError, match="--image-encoder"):
        RobosuiteDomain.run_config("lift", observations="image", image_encoder="pixels")


def test_a_folder_made_with_other_replay_or_probe_settings_is_refused(tmp_path):
    domain, config = RobosuiteDomain(RobosuiteSettings()), RobosuiteDomain.run_config("lift")
    spec, _ = plan(domain, config)
    (tmp_path / "config.json").write_text(json.dumps(run_settings(domain, config)))
    check_run_folder(tmp_path, domain, config, spec)
    other = RobosuiteDomain(RobosuiteSettings(replay=ReplayConfig(success_hold=None)))
    with pytest.raises(InputError, match="'domain_settings.replay.success_hold' = 10, not null"):
        check_run_folder(tmp_path, other, config, spec)
    pushed = RobosuiteDomain(RobosuiteSettings.for_task("lift", push_releases=1))
    with pytest.raises(InputError, match="'domain_settings.probes.push_releases' = 0, not 1"):
        check_run_folder(tmp_path, pushed, config, spec)
    check_run_folder(tmp_path, domain, replace(config, workers=7, ablations=()), spec)  # how, not what
    (tmp_path / "config.json").write_text(json.dumps({"task": "lift", "replay": {}}))  # an earlier version's
    with pytest.raises(InputError, match="earlier version"):
        check_run_folder(tmp_path, domain, config, spec)


@pytest.mark.robosuite
def test_interrupted_generation_resumes_to_the_same_file(lift, tmp_path):
    from modeground.domains.robosuite.robomimic import read_trajectories

    _, demos = lift
    domain = _with_sim(lift, RobosuiteSettings(replay=ReplayConfig(kinds=("detour", "gripper", "stop"))))
    draws = domain.draw_replays(demos, 5, np.random.default_rng(3))
    whole = replay_to_file(domain, demos, draws, tmp_path / "a.hdf5", Executor(1), part_size=2)

    def interrupt(_records):  # called once the first part (2 replays) is on disk
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        replay_to_file(domain, demos, draws, tmp_path / "b.hdf5", Executor(1), part_size=2, progress=interrupt)
    assert sorted(p.name for p in (tmp_path / "b.hdf5.parts").iterdir()) == ["manifest.json", "part_00000.hdf5"]
    resumed = replay_to_file(domain, demos, draws, tmp_path / "b.hdf5", Executor(1), part_size=2)
    assert (tmp_path / "a.hdf5").read_bytes() == (tmp_path / "b.hdf5").read_bytes()
    assert [e.success for e in resumed] == [e.success for e in whole]
    trajectories, env_args = read_trajectories(tmp_path / "b.hdf5")
    assert env_args["env_name"] == "Lift" and len(trajectories) == 5
    assert {t.info["perturbation"]["kind"] for t in trajectories} <= {"detour", "gripper", "stop"}
    with pytest.raises(InputError, match="unfinished replays of other draws"):
        (tmp_path / "c.hdf5.parts").mkdir()
        (tmp_path / "c.hdf5.parts" / "manifest.json").write_text(json.dumps({"count": 4}))
        replay_to_file(domain, demos, draws, tmp_path / "c.hdf5", Executor(1), part_size=2)


@pytest.mark.robosuite
@pytest.mark.slow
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
    assert set(results["ablations"]) == set(ABLATIONS)
    assert results["replays"] == 4 and results["demos"] == 2 and results["push_releases"] == 2
    assert results["oracle_calls"] == 6 and results["domain"] == "robosuite" and results["task"] == "lift"
    for name in ("demos.hdf5", "replays.hdf5", "spec.json", "segmentation.png", "model/model.safetensors"):
        assert (tmp_path / "run" / name).is_file(), name
    segmented = SegmentedDemos.load(tmp_path / "run" / "segmented_demos.npz")  # what 'modeground export' reads
    assert segmented.actions.shape[::2] == (2, 7) and segmented.fps == 20 and len(segmented.mode_names) == 3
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
    assert other.exit_code == 2 and "'replays.count' = 4, not 5" in " ".join(other.output.split())
    probed = runner.invoke(app, [*args, "--probe-rounds", "1"])  # the models here saw no probes
    assert probed.exit_code == 2 and "'probes.rounds' = 0, not 1" in " ".join(probed.output.split())
    pushed = runner.invoke(app, [*args[:-4], *args[-2:]])  # they saw push releases, which Lift's default has not
    assert pushed.exit_code == 2 and "push_releases' = 1, not 0" in " ".join(pushed.output.split())
    assert training_states() == states
    from_file = runner.invoke(app, [*args[:-1], str(tmp_path / "from_file"), "--demos-file",
                                    str(tmp_path / "run" / "demos.hdf5"), "--ablations", "none"])
    assert from_file.exit_code == 0, from_file.output
    copied = json.loads((tmp_path / "from_file" / "results.json").read_text())
    assert copied["mode_accuracy"] == results["mode_accuracy"] and "ablations" not in copied


@pytest.mark.robosuite
@pytest.mark.slow
def test_run_robosuite_spends_an_active_budget_aimed_by_mode_disagreement(tmp_path):
    from typer.testing import CliRunner

    from modeground.cli import app

    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["run", "robosuite", "--task", "lift", "--demos", "2", "--budget", "12",
                                      "--sampling", "active", "--sampling-rounds", "2", "--workers", "1", "--epochs",
                                      "3", "--hypotheses", "2", "--restarts", "1", "--ablations", "none",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output
    results = json.loads((out / "results.json").read_text())
    assert results["oracle_calls_by_stage"] == {"replays": 6, "probes 1": 3, "probes 2": 3}
    assert json.loads((out / "probes" / "model_1" / "model.json").read_text())["heads"] == 2  # the committee
    entropy = np.load(out / "uncertainty.npz")["demo_entropy"]
    assert entropy.shape[0] == 2 and np.nanmax(entropy) <= np.log(3) + 1e-6
    assert results["uncertainty"]["demo_entropy_max"] == pytest.approx(float(np.nanmax(entropy)))


@pytest.mark.robosuite
@pytest.mark.slow
def test_run_robosuite_from_masks_renders_each_image_once_and_resumes(tmp_path):
    from typer.testing import CliRunner

    from modeground.cli import app

    out = tmp_path / "run"
    args = ["run", "robosuite", "--task", "lift", "--demos", "2", "--replays", "4", "--workers", "1", "--epochs", "2",
            "--hypotheses", "2", "--observations", "mask", "--image-size", "32", "--keypoint-updates", "20",
            "--out", str(out)]
    first = CliRunner().invoke(app, args)
    assert first.exit_code == 0, first.output
    results = json.loads((out / "results.json").read_text())
    assert results["observations"] == "mask" and set(results["ablations"]) == {"kmeans", "states"}
    meta = json.loads((out / "model" / "model.json").read_text())
    assert meta["kind"] == "cnn" and meta["image_shape"] == [32, 32, 1] and meta["proprio"] == 8
    assert [p.relative_to(out).as_posix() for p in out.rglob("frames.h5")] == ["model/frames.h5"]  # both restarts'
    assert results["rendered_images"] > 0 and 0.0 <= results["mode_accuracy"] <= 1.0
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0, again.output
    rerun = json.loads((out / "results.json").read_text())
    assert rerun["mode_accuracy"] == results["mode_accuracy"]
    assert rerun["rendered_images"] < results["rendered_images"]  # the training images were in the frame file
    refused = CliRunner().invoke(app, ["rollout", "robosuite", "--run", str(out)])
    assert refused.exit_code == 2 and "reads masks" in refused.output
