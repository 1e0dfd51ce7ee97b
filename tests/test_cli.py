import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from modeground.cli import app

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_help_lists_commands():
    result = run("--help")
    for command in ("nav", "augment", "train", "evaluate", "run", "plan", "report", "export", "reproduce"):
        assert command in result.output


def test_end_to_end_small(tmp_path):
    task, demos, data = tmp_path / "task.json", tmp_path / "demos.npz", tmp_path / "data.npz"
    assert run("nav", "new", "--modes", 3, "--seed", 1, "--out", task).exit_code == 0
    assert run("nav", "demos", "--task", task, "--n", 4, "--seed", 1, "--out", demos).exit_code == 0
    result = run("augment", "--task", task, "--demos", demos, "--n-success", 100, "--n-fail", 100, "--seed", 1,
                 "--out", data)
    assert result.exit_code == 0 and 0 < json.loads(result.output)["raw_success_fraction"] < 1
    model = tmp_path / "model"
    result = run("train", "--task", task, "--data", data, "--seed", 0, "--epochs", 10, "--hypotheses", 2, "--out", model)
    assert result.exit_code == 0, result.output
    assert (model / "model.safetensors").is_file() and (model / "model.json").is_file()
    result = run("evaluate", "--task", task, "--model", model, "--data", data)
    metrics = json.loads(result.output)
    assert set(metrics) == {"mode_overlap", "mode_miou", "label_accuracy"}
    assert 0 <= metrics["mode_miou"] <= 1
    kmeans = tmp_path / "kmeans"
    assert run("train", "--task", task, "--data", data, "--ablation", "kmeans", "--out", kmeans).exit_code == 0
    assert "mode_overlap" in json.loads(run("evaluate", "--task", task, "--model", kmeans).output)


def test_train_failure_loss_option(tmp_path):
    task, demos, data = tmp_path / "task.json", tmp_path / "demos.npz", tmp_path / "data.npz"
    run("nav", "new", "--modes", 3, "--seed", 1, "--out", task)
    run("nav", "demos", "--task", task, "--n", 4, "--seed", 1, "--out", demos)
    run("augment", "--task", task, "--demos", demos, "--n-success", 50, "--n-fail", 50, "--seed", 1, "--out", data)
    trained = {}
    for form in ("paper", "log"):
        result = run("train", "--task", task, "--data", data, "--epochs", 2, "--hypotheses", 1,
                     "--failure-loss", form, "--out", tmp_path / form)
        assert result.exit_code == 0, result.output
        trained[form] = json.loads(result.output)["final_losses"]["fail"]
        config = json.loads((tmp_path / form / "train.json").read_text())["config"]
        assert (config["log_failures"], config["weights"]["failure"]) == ((False, 1.0) if form == "paper" else (True, 0.5))
    assert -1 <= trained["paper"] <= 0 <= trained["log"]  # the paper's term is clipped at -1, the log one at 0
    result = run("train", "--task", task, "--data", data, "--failure-loss", "squared", "--out", tmp_path / "bad")
    assert result.exit_code == 2 and "--failure-loss" in result.output and not (tmp_path / "bad").exists()
    result = run("train", "--task", task, "--data", data, "--epochs", 2, "--hypotheses", 1, "--restarts", 2,
                 "--out", tmp_path / "restarts")
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "restarts" / "train.json").read_text())["summary"]
    assert [r["seed"] for r in summary["restarts"]] == [0, 1] and summary["kept_restart"] in (0, 1)


@pytest.mark.slow
def test_run_nav_writes_results_and_plots(tmp_path):
    out = tmp_path / "run"
    result = run("run", "nav", "--modes", 3, "--seed", 2, "--n-success", 300, "--n-fail", 300, "--epochs", 6,
                 "--hypotheses", 2, "--refine-rounds", 1, "--ablations", "all",
                 "--policies", "--episodes", 10, "--policy-seeds", 2, "--out", out)
    assert result.exit_code == 0, result.output
    results = json.loads((out / "results.json").read_text())
    for key in ("mode_overlap", "mode_miou", "label_accuracy", "train_seconds", "seed", "version", "refine_seconds"):
        assert key in results
    refine = json.loads((out / "model" / "train.json").read_text())["refine"]
    assert [r["replays"] for r in refine["rounds"]] == [1200]  # 600 + 600 aimed at the boundaries
    assert results["final_losses"] == refine["rounds"][0]["final_losses"]
    saved = json.loads(run("evaluate", "--task", out / "task.json", "--model", out / "model").output)
    assert saved["mode_overlap"] == round(results["mode_overlap"], 4)  # the refined model is the one saved
    assert set(results["ablations"]) == {"no_counterfactual", "wrong_feasibility", "no_prediction_losses", "kmeans"}
    assert set(results["policies"]) == {"bc", "glide_bc", "glide_planning"}
    for block in results["policies"].values():
        assert {"success", "success_perturbed", "stderr", "stderr_perturbed", "episodes"} <= set(block)
        assert block["episodes"] == 10 and len(block["per_seed"]) == 2 and 0 <= block["success"] <= 1
    for plot in ("task.png", "replays.png", "mode_map.png", "segmentation.png", "ablations.png", "policies.png",
                 "episode_bc.png", "episode_glide_bc.png", "episode_glide_planning.png"):
        assert (out / plot).stat().st_size > 1000
    config = json.loads((out / "config.json").read_text())
    assert config["seed"] == 2 and config["llm"]["backend"] == "recorded"
    assert config["domain"] == "nav" and config["replays"]["successes"] == config["replays"]["failures"] == 300
    assert "<plan>" in (out / "plan_reply.txt").read_text()
    assert json.loads((out / "spec.json").read_text())["modes"][1]["name"] == "move_inside_polygon_1"
    page = (out / "report.html").read_text()  # written by the run; the command writes it again
    assert run("report", out).exit_code == 0 and (out / "report.html").read_text() == page
    assert "Failures explained" in page and "policies.png" in page
    assert run("export", "--run", out, "--format", "robomimic", "--out", tmp_path / "d.hdf5").exit_code == 0
    with h5py.File(tmp_path / "d.hdf5") as f:
        assert len(f["data"]) == 6 and f["data/demo_0/modes"].shape == f["data/demo_0/obs/x"].shape[:1]
    refused = run("export", "--run", tmp_path, "--format", "robomimic", "--out", tmp_path / "e.hdf5")
    assert refused.exit_code != 0 and "segmented_demos.npz" in refused.output


def test_run_nav_spends_a_budget_by_the_sampling_and_refuses_it_beside_explicit_counts(tmp_path):
    out = tmp_path / "run"
    result = run("run", "nav", "--modes", 3, "--seed", 1, "--budget", 200, "--sampling", "active",
                 "--sampling-rounds", 2, "--epochs", 4, "--hypotheses", 2, "--initial-mode-prior", 0.7, "--out", out)
    assert result.exit_code == 0, result.output
    results = json.loads((out / "results.json").read_text())
    calls = results["oracle_calls_by_stage"]
    assert {k: v for k, v in calls.items() if k != "test"} == {"replays": 80, "probes 1": 60, "probes 2": 60}
    config = json.loads((out / "config.json").read_text())
    assert config["budget"] == 200 and config["probes"]["aim"] == "uncertainty"
    assert config["probes"]["measure"] == "auto" and config["train"]["weights"]["initial_mode_prior"] == 0.7
    assert config["train"]["min_updates"] == 0  # '--epochs 4' means 4, on however few replays
    for args, message in ((("--budget", 100, "--n-success", 50), "either '--budget'"),
                          (("--sampling", "active"), "splits a '--budget'"),
                          (("--budget", 100, "--sampling", "greedy"), "expected one of uniform, active, boundary"),
                          (("--budget", 100, "--uncertainty", "variance"), "'--uncertainty' is 'variance'"),
                          (("--initial-mode-prior", -1), "--initial-mode-prior")):
        result = run("run", "nav", "--modes", 3, *args, "--out", tmp_path / "refused")
        assert result.exit_code == 2 and message in result.output, result.output
    assert not (tmp_path / "refused").exists()


def test_run_nav_on_images_trains_a_cnn_beside_the_state_classifier_and_resumes(tmp_path):
    out = tmp_path / "run"
    args = ("run", "nav", "--modes", 3, "--seed", 0, "--observations", "image", "--image-size", 32,
            "--n-success", 40, "--n-fail", 40, "--epochs", 3, "--hypotheses", 2, "--keypoint-updates", 10, "--out", out)
    result = run(*args)
    assert result.exit_code == 0, result.output
    results = json.loads((out / "results.json").read_text())
    cnn = json.loads((out / "model" / "model.json").read_text())
    assert cnn["kind"] == "cnn" and cnn["background"] and cnn["components"] == 2  # the still table subtracted
    trained = json.loads((out / "model" / "train.json").read_text())
    assert trained["config"]["image_encoder"] == "keypoints" and trained["config"]["keypoint_updates"] == 10
    assert len(trained["summary"]["restarts"]) == 4  # the CNN's heads, on one encoder; the states ablation once
    assert "restarts" not in json.loads((out / "ablations" / "states" / "train.json").read_text())["summary"]
    assert json.loads((out / "ablations" / "states" / "model.json").read_text())["kind"] == "mlp"
    assert 0 <= results["mode_miou"] <= 1 and 0 <= results["ablations"]["states"]["mode_miou"] <= 1
    assert results["replays"] == 80 and "probes" not in results
    with h5py.File(out / "model" / "frames.h5") as f:
        assert f["pixels"].shape[1:] == (32, 32, 3) and f["pixels"].dtype == np.uint8
    assert (out / "ablations.png").stat().st_size > 1000  # the pixel map beside the state map
    config = json.loads((out / "config.json").read_text())
    assert config["domain_settings"]["observations"] == "image" and config["probes"]["rounds"] == 0
    again = run(*args)
    assert again.exit_code == 0 and json.loads((out / "results.json").read_text())["mode_miou"] == results["mode_miou"]
    saved = json.loads(run("evaluate", "--task", out / "task.json", "--model", out / "model").output)
    assert saved["mode_miou"] == round(results["mode_miou"], 4)  # the saved CNN, seen through the task's camera
    refused = run("rollout", "nav", "--task", out / "task.json", "--model", out / "model", "--episodes", 1)
    assert refused.exit_code == 2 and "ablations/states" in refused.output
    for extra, message in ((("--observations", "pixels"), "'--observations' is 'pixels'"),
                           (("--observations", "image", "--image-size", 30), "multiple of 4"),
                           (("--observations", "image", "--policies"), "'--policies' needs '--observations state'")):
        result = run("run", "nav", "--modes", 3, *extra, "--out", tmp_path / "refused")
        assert result.exit_code == 2 and message in result.output, result.output
    assert not (tmp_path / "refused").exists()


def test_run_nav_on_images_aims_its_rounds_by_a_state_classifier_when_asked(tmp_path):
    out = tmp_path / "run"
    result = run("run", "nav", "--modes", 3, "--seed", 0, "--observations", "image", "--image-size", 32,
                 "--budget", 60, "--sampling", "boundary", "--sampling-rounds", 1, "--aim-on", "states",
                 "--epochs", 2, "--hypotheses", 2, "--ablations", "none", "--image-encoder", "end-to-end",
                 "--image-restarts", 2, "--out", out)
    assert result.exit_code == 0, result.output
    assert json.loads((out / "probes" / "model_1" / "model.json").read_text())["kind"] == "mlp"
    assert "restarts" not in json.loads((out / "probes" / "model_1" / "train.json").read_text())["summary"]
    model = json.loads((out / "model" / "model.json").read_text())
    assert model["kind"] == "cnn" and not model["background"]  # end to end: the paper's CNN, on the colour image
    cnn = json.loads((out / "model" / "train.json").read_text())
    assert [r["seed"] for r in cnn["summary"]["restarts"]] == [0, 1] and cnn["config"]["restarts"] == 2
    assert json.loads((out / "config.json").read_text())["probes"]["aim_on"] == "states"
    assert json.loads((out / "results.json").read_text())["oracle_calls"] >= 60
    assert json.loads((out / "model" / "train.json").read_text())["config"]["image_encoder"] == "end-to-end"
    for extra, message in ((("--budget", 60, "--sampling", "boundary", "--aim-on", "pixels"), "'--aim-on' is 'pixels'"),
                           (("--image-encoder", "autoencoder"), "'--image-encoder' is 'autoencoder'"),
                           (("--refine-rounds", 1, "--aim-on", "states"), "rounds aimed by a state classifier")):
        refused = run("run", "nav", "--modes", 3, "--observations", "image", *extra, "--out", tmp_path / "refused")
        assert refused.exit_code == 2 and message in refused.output, refused.output
    assert not (tmp_path / "refused").exists()
    too_many = run("run", "nav", "--modes", 3, "--observations", "image", "--image-size", 32, "--n-success", 10,
                   "--n-fail", 10, "--epochs", 1, "--keypoint-updates", 1, "--keypoint-components", 17,
                   "--ablations", "none", "--out", tmp_path / "components")
    assert too_many.exit_code == 2 and "'--keypoint-components' is 17" in too_many.output, too_many.output


def _bad_task(tmp_path):
    path = tmp_path / "bad_task.json"
    path.write_text(json.dumps({"kind": "polygon-nav", "bounds": [[-8, 8], [-8, 8]],
                                "polygons": [[[0, 0], [2, 0], [1, 1], [2, 2], [0, 2]]]}))
    return path


def _states_of_width(tmp_path, width: int):
    path = tmp_path / f"width_{width}.npz"
    np.savez(path, states=np.zeros((4, 10, width), np.float32), success=np.array([True, False, True, False]))
    return path


def _model_of_width(tmp_path, width: int):
    from modeground.grounding.model import ClassifierConfig, ModeClassifier

    path = tmp_path / f"model_{width}"
    ModeClassifier(ClassifierConfig(input_dim=width, num_modes=3)).save(path)
    return path


def test_bad_inputs_exit_2_and_write_nothing(tmp_path):
    good_task = tmp_path / "task.json"
    run("nav", "new", "--modes", 3, "--seed", 0, "--out", good_task)
    one_class = tmp_path / "one_class.npz"
    np.savez(one_class, states=np.zeros((4, 10, 2), np.float32), success=np.ones(4, bool))
    demos = tmp_path / "demos.npz"
    run("nav", "demos", "--task", good_task, "--n", 3, "--out", demos)
    cases = [
        ("augment", "--task", good_task, "--demos", demos, "--n-fail", 0),
        ("train", "--task", _bad_task(tmp_path), "--data", one_class),
        ("train", "--task", good_task, "--data", one_class),
        ("train", "--task", good_task, "--data", one_class, "--ablation", "nonsense"),
        ("train", "--task", good_task, "--data", tmp_path / "missing.npz"),
        ("run", "nav", "--task", _bad_task(tmp_path)),
        ("run", "nav", "--modes", 1),
        ("run", "robosuite", "--task", "lift", "--replays", 0),
        ("run", "robosuite", "--task", "lift", "--policies", "--conditioning", "mixture"),
        ("run", "robosuite", "--task", "lift", "--policies", "--chunk", 0),
        ("run", "nav", "--modes", 3, "--ablations", "no_such_ablation"),
        ("run", "nav", "--modes", 3, "--demos-file", one_class),
        ("train", "--task", good_task, "--data", _states_of_width(tmp_path, 1)),
        ("nav", "demos", "--task", good_task, "--n", 0),
    ]
    for n, case in enumerate(cases):
        out = tmp_path / f"out{n}"
        result = run(*case, "--out", out)
        assert result.exit_code == 2, (case, result.output)
        assert "Traceback" not in result.output
        assert not out.exists()


def test_states_and_models_of_another_width_are_refused_naming_them(tmp_path):
    task = tmp_path / "task.json"
    run("nav", "new", "--modes", 3, "--seed", 0, "--out", task)
    narrow = _states_of_width(tmp_path, 1)
    result = run("train", "--task", task, "--data", narrow, "--epochs", 1, "--out", tmp_path / "m")
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert f"{narrow}: field 'states' has shape (4, 10, 1)" in " ".join(result.output.split())
    model = _model_of_width(tmp_path, 1)
    result = run("evaluate", "--task", task, "--model", model)
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert f"{model}: the model reads states of 1 columns" in " ".join(result.output.split())


def test_console_script_runs_as_module():
    result = subprocess.run([sys.executable, "-m", "modeground", "--help"], capture_output=True, text=True,
                            env={**os.environ, "COLUMNS": "120"})
    assert result.returncode == 0 and "evaluate" in result.stdout


def test_plan_works_offline_for_every_recorded_task(tmp_path):
    from modeground.domains.nav.generator import generate_task
    from modeground.llm.recordings import load_recordings
    from modeground.spec import TaskSpec

    for recording in load_recordings():
        out = tmp_path / f"{recording.name}.json"
        result = run("plan", recording.task, "--out", out)
        assert result.exit_code == 0, result.output
        assert "feasibility matrix" in result.output
        spec = TaskSpec.load(out)
        assert spec.task == recording.task and set(spec.features) <= set(recording.features)
        if recording.name.startswith("nav_"):
            nav = generate_task(spec.num_modes, seed=0)
            assert nav.description() == recording.task
            np.testing.assert_array_equal(spec.feasibility_matrix(), nav.spec().feasibility_matrix())


def test_train_uses_a_planned_spec(tmp_path):
    task, demos, data, spec = (tmp_path / n for n in ("task.json", "demos.npz", "data.npz", "spec.json"))
    run("nav", "new", "--modes", 4, "--seed", 3, "--out", task)
    run("nav", "demos", "--task", task, "--n", 4, "--seed", 3, "--out", demos)
    run("augment", "--task", task, "--demos", demos, "--n-success", 50, "--n-fail", 50, "--out", data)
    from modeground.domains.nav.task import PolygonTask

    assert run("plan", PolygonTask.load(task).description(), "--features", "x,y", "--out", spec).exit_code == 0
    model = tmp_path / "model"
    result = run("train", "--spec", spec, "--data", data, "--epochs", 3, "--hypotheses", 2, "--out", model)
    assert result.exit_code == 0, result.output
    trained = json.loads((model / "train.json").read_text())["spec"]
    assert trained == json.loads(spec.read_text())
    assert json.loads((model / "model.json").read_text())["feature_names"] == ["x", "y"]


def test_plan_rejects_bad_options_and_writes_nothing(tmp_path):
    out = tmp_path / "spec.json"
    cases = [("plan", "juggle three balls"),  # no recording and no live backend
             ("plan", "lift the cube from the table", "--features", "cube_pos,,gripper_state"),
             ("plan", "lift the cube from the table", "--backend", "gpt")]
    for case in cases:
        result = run(*case, "--out", out)
        assert result.exit_code == 2, (case, result.output)
        assert "Traceback" not in result.output and not out.exists()


@pytest.mark.slow
def test_rollout_command(tmp_path):
    out = tmp_path / "run"
    assert run("run", "nav", "--modes", 3, "--seed", 1, "--n-success", 500, "--n-fail", 500, "--epochs", 30,
               "--hypotheses", 2, "--refine-rounds", 0, "--out", out).exit_code == 0
    args = ["rollout", "nav", "--task", out / "task.json", "--model", out / "model", "--episodes", 6, "--perturb"]
    result = run(*args, "--plot", tmp_path / "episode.png", "--video", tmp_path / "episode.gif",
                 "--out", tmp_path / "rollout.json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["policy"] == "glide_planning" and summary["episodes"] == 6 and summary["perturb"]
    report = json.loads((tmp_path / "rollout.json").read_text())
    assert len(report["per_seed"]) == 1 and all("text" in f for f in report["failures"])
    assert (tmp_path / "episode.png").stat().st_size > 1000 and (tmp_path / "episode.gif").stat().st_size > 1000
    for bad in (["--policy", "dagger"], ["--video", tmp_path / "v.avi"], ["--demos", tmp_path / "none.npz"]):
        result = run(*args, *bad)
        assert result.exit_code == 2 and "Traceback" not in result.output, (bad, result.output)
