"""Meta-World through the one run loop: the command, its results, resume and workers."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from modeground.domains.metaworld.domain import MetaWorldDomain, MetaWorldSettings
from modeground.domains.metaworld.episode import load_episodes
from modeground.domains.metaworld.rollouts import GRIPPER_TRAVEL_STEPS
from modeground.manipulation.grounding import ABLATIONS
from modeground.manipulation.probes import ProbeConfig
from modeground.segmented import SegmentedDemos


@pytest.mark.metaworld
def test_replays_are_the_same_in_a_worker_as_here(pick_place):
    sim, demos = pick_place
    domain = MetaWorldDomain(MetaWorldSettings())
    domain._sim = sim
    draws = domain.draw_replays(demos, 4, np.random.default_rng(0))
    here = domain.replay(demos, draws)
    fresh = MetaWorldDomain(MetaWorldSettings())  # its own environment, as a worker process makes
    there = fresh.replay(demos, draws[2:])
    assert [r.attrs for r in here[2:]] == [r.attrs for r in there]
    assert all(np.array_equal(a.features, b.features) for a, b in zip(here[2:], there))
    data = domain.trajectories(here)
    assert data.states.shape == (4, max(len(r) for r in here), 16)
    assert data.success.tolist() == [r.success for r in here]
    assert domain.ground_truth().modes(here).shape == data.states.shape[:2]


@pytest.mark.metaworld
def test_probes_let_go_in_the_hold_and_stop_around_the_change_into_the_last_mode(pick_place):
    sim, demos = pick_place
    domain = MetaWorldDomain(MetaWorldSettings(probes=ProbeConfig(per_boundary=2, final_stops=True)))
    domain._sim = sim
    truth = domain.ground_truth().modes(demos)  # a grounding that segments as the simulator does
    plan = domain.probes(lambda states: truth, None, demos)(None, np.random.default_rng(0))
    for demo, probe in plan:
        changes = np.flatnonzero(truth[demo, 1:len(demos[demo])] != truth[demo, :len(demos[demo]) - 1]) + 1
        if probe.kind == "stop":
            assert abs(probe.start - changes[-1]) <= ProbeConfig().half_width
        else:  # counted from the Sawyer's closing time, not the Panda's
            assert probe.kind == "gripper"
            assert probe.toggle_start >= np.flatnonzero(demos[demo].actions[:, 3] > 0)[0] + GRIPPER_TRAVEL_STEPS
    kinds = [probe.kind for _, probe in plan]
    assert kinds.count("stop") == 2 * len(demos) and kinds.count("gripper") >= 2
    picked = [next(x for x in plan if x[1].kind == kind) for kind in ("gripper", "stop")]
    replays = domain.trajectories(domain.replay(demos, picked))
    assert replays.perturbations == ("gripper release", "stop")
    assert replays.perturbed_steps[1, 0] == replays.lengths[1] - 1  # where the stop came to rest


def test_stop_probes_need_probe_rounds(tmp_path):
    from typer.testing import CliRunner

    from modeground.cli import app

    result = CliRunner().invoke(app, ["run", "metaworld", "--task", "assembly-v3", "--probe-rounds", "0", "--out",
                                       str(tmp_path / "run")])
    assert not (tmp_path / "run").exists()
    assert result.exit_code == 2 and "stop probes are placed in probe rounds" in " ".join(result.output.split())


def test_assembly_and_pick_place_stop_in_their_probe_rounds_by_default_and_every_task_reads_the_hand_s_motion():
    assembly, hammer = MetaWorldDomain.run_config("assembly-v3", 3), MetaWorldDomain.run_config("hammer-v3", 3)
    assert assembly.seed == 3 and assembly.probes.rounds == 2 and hammer.probes.rounds == 0
    assert (assembly.train.weights.outcome, assembly.train.weights.initial_mode_prior) == (3.0, 0.0)
    assert (hammer.train.weights.outcome, hammer.train.weights.initial_mode_prior) == (1.0, 0.3)
    assert assembly.train.dynamics_controls == hammer.train.dynamics_controls == ("robot0_eef_pos", "gripper_state")
    assert MetaWorldDomain.run_config("assembly-v3", 3, stop_probes=False) == hammer
    assert MetaWorldDomain.run_config("pick-place-v3", 3) == assembly
    for task in ("assembly-v3", "pick-place-v3"):
        assert MetaWorldSettings.for_task(task).probes.final_stops
        assert not MetaWorldSettings.for_task(task, stop_probes=False).probes.final_stops
    assert not MetaWorldSettings.for_task("hammer-v3").probes.final_stops
    domain = MetaWorldDomain(MetaWorldSettings.for_task("assembly-v3"))
    assert domain.train_config() == replace(assembly.train, seed=0)


@pytest.mark.metaworld
@pytest.mark.slow
def test_run_metaworld_end_to_end_and_rerun(tmp_path):
    pytest.importorskip("metaworld", reason="the [metaworld] extra is not installed")
    from typer.testing import CliRunner

    from modeground.cli import app

    runner = CliRunner()
    out = tmp_path / "run"
    args = ["run", "metaworld", "--task", "hammer-v3", "--demos", "2", "--replays", "8", "--workers", "2",
            "--epochs", "3", "--hypotheses", "2", "--out", str(out)]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    results = json.loads((out / "results.json").read_text())
    assert results["domain"] == "metaworld" and results["task"] == "hammer-v3"
    assert 0.0 <= results["mode_accuracy"] <= 1.0 and set(results["ablations"]) == set(ABLATIONS)
    assert results["replays"] == 8 and results["demos"] == 2 and results["oracle_calls"] == 8
    for name in ("demos.hdf5", "replays.hdf5", "spec.json", "segmentation.png", "model/model.safetensors"):
        assert (out / name).is_file(), name
    segmented = SegmentedDemos.load(out / "segmented_demos.npz")  # what 'modeground export' reads
    assert segmented.actions.shape[::2] == (2, 4) and segmented.fps == 80
    assert segmented.features[0] == ("hammer_pos", 3) and segmented.action_names[-1] == "gripper"
    first_demo = load_episodes(out / "demos.hdf5", "hammer-v3", segmented.states.shape[2])[0]
    assert np.array_equal(segmented.actions[0, :len(first_demo)], first_demo.actions)
    states = {p: p.read_bytes() for p in (out / "model").rglob("train_state.json")}
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    rerun = json.loads((out / "results.json").read_text())
    assert rerun["mode_accuracy"] == results["mode_accuracy"] and rerun["replay_seconds"] == results["replay_seconds"]
    assert {p: p.read_bytes() for p in (out / "model").rglob("train_state.json")} == states
    # only the task differs: hammer's impulse onsets, and no stop probes as hammer has none
    other = runner.invoke(app, [*args[:3], "assembly-v3", *args[4:], "--motion-onsets", "--no-stop-probes"])
    message = " ".join(other.output.split())
    assert other.exit_code == 2 and "'domain_settings.task' = \"hammer-v3\", not \"assembly-v3\"" in message


def test_hammer_learns_where_impulses_succeed_by_default():
    assert MetaWorldSettings.for_task("hammer-v3").motion_onsets
    assert not MetaWorldSettings.for_task("assembly-v3").motion_onsets
    assert not MetaWorldSettings.for_task("hammer-v3", motion_onsets=False).motion_onsets
