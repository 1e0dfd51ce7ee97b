import json
import os
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from modeground.cli import app

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_help_lists_commands():
    result = run("--help")
    for command in ("nav", "augment", "train", "evaluate", "run"):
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


def test_run_nav_writes_results_and_plots(tmp_path):
    out = tmp_path / "run"
    result = run("run", "nav", "--modes", 3, "--seed", 2, "--epochs", 6, "--hypotheses", 2, "--ablations", "--out", out)
    assert result.exit_code == 0, result.output
    results = json.loads((out / "results.json").read_text())
    for key in ("mode_overlap", "mode_miou", "label_accuracy", "train_seconds", "seed", "version"):
        assert key in results
    assert set(results["ablations"]) == {"no_counterfactual", "wrong_feasibility", "no_prediction_losses", "kmeans"}
    for plot in ("task.png", "replays.png", "mode_map.png", "segmentation.png", "ablations.png"):
        assert (out / plot).stat().st_size > 1000
    assert json.loads((out / "config.json").read_text())["seed"] == 2


def _bad_task(tmp_path):
    path = tmp_path / "bad_task.json"
    path.write_text(json.dumps({"kind": "polygon-nav", "bounds": [[-8, 8], [-8, 8]],
                                "polygons": [[[0, 0], [2, 0], [1, 1], [2, 2], [0, 2]]]}))
    return path


def test_bad_inputs_exit_2_and_write_nothing(tmp_path):
    good_task = tmp_path / "task.json"
    run("nav", "new", "--modes", 3, "--seed", 0, "--out", good_task)
    one_class = tmp_path / "one_class.npz"
    np.savez(one_class, states=np.zeros((4, 10, 2), np.float32), success=np.ones(4, bool))
    cases = [
        ("train", "--task", _bad_task(tmp_path), "--data", one_class),
        ("train", "--task", good_task, "--data", one_class),
        ("train", "--task", good_task, "--data", one_class, "--ablation", "nonsense"),
        ("train", "--task", good_task, "--data", tmp_path / "missing.npz"),
        ("run", "nav", "--task", _bad_task(tmp_path)),
    ]
    for n, case in enumerate(cases):
        out = tmp_path / f"out{n}"
        result = run(*case, "--out", out)
        assert result.exit_code == 2, (case, result.output)
        assert "Traceback" not in result.output
        assert not out.exists()


def test_console_script_runs_as_module():
    result = subprocess.run([sys.executable, "-m", "modeground", "--help"], capture_output=True, text=True,
                            env={**os.environ, "COLUMNS": "120"})
    assert result.returncode == 0 and "evaluate" in result.stdout
