import json
from dataclasses import replace

import pytest

import modeground.pipeline as pipeline
from modeground.domains.nav.generator import generate_task
from modeground.errors import InputError
from modeground.grounding.refine import RefineConfig
from modeground.pipeline import NavRunConfig, run_nav


def small_nav_config() -> NavRunConfig:
    base = NavRunConfig()
    train = replace(base.train, hypotheses=2, race_epochs=2, epochs=4, anneal_epochs=2, warmup_epochs=1)
    return replace(base, modes=3, seed=1, demos=4, n_success=150, n_fail=150, n_test=60, train=train,
                   refine=RefineConfig(rounds=2, epochs=2, batch_size=100))


def _stop_at(stage: str, epoch: int):
    def progress(name, done, total, *note):
        if (name, done) == (stage, epoch):
            raise KeyboardInterrupt
    return progress


def test_resumed_run_takes_the_finished_rounds(tmp_path, monkeypatch):
    task, config = generate_task(3, 1), small_nav_config()
    config = replace(config, refine=replace(config.refine, epochs=4))  # a checkpoint every epoch
    whole = run_nav(task, config, tmp_path / "whole")
    interrupted = tmp_path / "interrupted"
    with pytest.raises(KeyboardInterrupt):
        run_nav(task, config, interrupted, progress=_stop_at("refine 2", 3))
    assert (interrupted / "model" / "rounds" / "round_2" / "fine_tune" / "train_state.json").is_file()
    tuned, ticks = [], []
    fine_tune = pipeline.fine_tune
    monkeypatch.setattr(pipeline, "fine_tune", lambda *args, **kw: tuned.append(1) or fine_tune(*args, **kw))
    resumed = run_nav(task, config, interrupted, resume=True, progress=lambda name, done, total, *note:
                      name.startswith("refine") and ticks.append((name, done)))
    assert len(tuned) == 1  # only the unfinished round is trained again, from its checkpoint at epoch 2
    assert ticks == [("refine 2", 3), ("refine 2", 4)]
    assert not (interrupted / "model" / "rounds" / "round_2" / "fine_tune").exists()
    assert (resumed["mode_overlap"], resumed["mode_miou"]) == (whole["mode_overlap"], whole["mode_miou"])
    model_bytes = [(run / "model" / "model.safetensors").read_bytes() for run in (interrupted, tmp_path / "whole")]
    assert model_bytes[0] == model_bytes[1]
    rounds = [json.loads((run / "model" / "train.json").read_text())["refine"]["rounds"]
              for run in (interrupted, tmp_path / "whole")]
    assert [r["replays"] for r in rounds[0]] == [r["replays"] for r in rounds[1]] == [600, 900]
    # rounds saved before a setting existed are taken when it is at its default
    for path in (interrupted / "model" / "rounds").glob("round_*/round.json"):
        saved = json.loads(path.read_text())
        del saved["settings"]["train"]["restarts"]
        path.write_text(json.dumps(saved))
    tuned.clear()
    again = run_nav(task, config, interrupted, resume=True)
    assert not tuned and again["mode_miou"] == whole["mode_miou"]
    with pytest.raises(InputError, match="other settings"):
        run_nav(task, replace(config, refine=replace(config.refine, epochs=3)), interrupted, resume=True)
