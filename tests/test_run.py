"""The one run loop (modeground.run) on the 2D domain: resume, the settings check, streams, workers."""

import json
from dataclasses import replace

import numpy as np
import pytest

import modeground.run as run_module
from modeground.config import ReplayBudget
from modeground.data import TrajectorySet
from modeground.domains.nav.domain import NavDomain
from modeground.domains.nav.generator import generate_task
from modeground.errors import InputError
from modeground.run import run, stream


def small_config(seed: int = 1):
    base = NavDomain.run_config(seed)
    train = replace(base.train, hypotheses=2, race_epochs=2, epochs=4, anneal_epochs=2, warmup_epochs=1, min_updates=0)
    budget = ReplayBudget(successes=150, failures=150)
    probes = replace(base.probes, rounds=2, budget=budget,
                     fine_tune=replace(base.probes.fine_tune, epochs=4, batch_size=100))  # a checkpoint every epoch
    return replace(base, demos=4, replays=budget, test=ReplayBudget(successes=30, failures=30), train=train,
                   probes=probes)


def _stop_at(stage: str, epoch: int):
    def progress(name, done, total, *note):
        if (name, done) == (stage, epoch):
            raise KeyboardInterrupt
    return progress


def test_resumed_run_takes_the_finished_rounds(tmp_path, monkeypatch):
    domain, config = NavDomain(generate_task(3, 1)), small_config()
    whole = run(domain, config, tmp_path / "whole")
    interrupted = tmp_path / "interrupted"
    with pytest.raises(KeyboardInterrupt):
        run(domain, config, interrupted, progress=_stop_at("refine 2", 3))
    assert (interrupted / "probes" / "round_2" / "fine_tune" / "train_state.json").is_file()
    tuned, ticks = [], []
    fine_tune = run_module.fine_tune
    monkeypatch.setattr(run_module, "fine_tune", lambda *args, **kw: tuned.append(1) or fine_tune(*args, **kw))
    resumed = run(domain, config, interrupted, progress=lambda name, done, total, *note:
                  name.startswith("refine") and ticks.append((name, done)))
    assert len(tuned) == 1  # only the unfinished round is trained again, from its checkpoint at epoch 2
    assert ticks == [("refine 2", 3), ("refine 2", 4)]
    assert not (interrupted / "probes" / "round_2" / "fine_tune").exists()
    assert (resumed["mode_overlap"], resumed["mode_miou"]) == (whole["mode_overlap"], whole["mode_miou"])
    model_bytes = [(r / "model" / "model.safetensors").read_bytes() for r in (interrupted, tmp_path / "whole")]
    assert model_bytes[0] == model_bytes[1]
    rounds = [json.loads((r / "model" / "train.json").read_text())["refine"]["rounds"]
              for r in (interrupted, tmp_path / "whole")]
    assert [r["replays"] for r in rounds[0]] == [r["replays"] for r in rounds[1]] == [600, 900]
    tuned.clear()
    again = run(domain, config, interrupted)
    assert not tuned and again["mode_miou"] == whole["mode_miou"]


def test_a_folder_made_with_other_settings_is_refused_naming_the_setting(tmp_path):
    domain, config = NavDomain(generate_task(3, 1)), small_config()
    config = replace(config, probes=replace(config.probes, rounds=0))
    run(domain, config, tmp_path)
    with pytest.raises(InputError, match="'train.epochs' = 4, not 3"):
        run(domain, replace(config, train=replace(config.train, epochs=3)), tmp_path)
    with pytest.raises(InputError, match="'replays.successes' = 150, not 140"):
        run(domain, replace(config, replays=ReplayBudget(successes=140, failures=150)), tmp_path)
    with pytest.raises(InputError, match="'domain_settings.task.polygons'"):
        run(NavDomain(generate_task(3, 2)), config, tmp_path)
    saved = json.loads((tmp_path / "config.json").read_text())
    del saved["train"]["restarts"]  # a setting added since the folder was made counts at its default
    (tmp_path / "config.json").write_text(json.dumps(saved))
    assert run(domain, replace(config, ablations=("kmeans",)), tmp_path)["ablations"]["kmeans"]["mode_overlap"] > 0
    with_policies = NavDomain(domain.task, replace(domain.config, policies=True, policy=replace(
        domain.config.policy, episodes=5, seeds=1)))  # evaluated after training: the folder is taken
    assert run(with_policies, config, tmp_path)["policies"]["bc"]["episodes"] == 5


def test_named_streams_differ_and_repeat():
    draws = {name: stream(3, name, 1).random(4).tolist() for name in ("test", "probes")}
    assert draws["test"] != draws["probes"]
    assert stream(3, "test", 1).random(4).tolist() == draws["test"]
    assert stream(3, "probes", 2).random(4).tolist() != draws["probes"]
    assert stream(3, "replays").random(4).tolist() == np.random.default_rng(3).random(4).tolist()


def test_the_same_seed_gives_the_same_replays_whatever_the_worker_count(tmp_path):
    domain, config = NavDomain(generate_task(3, 1)), small_config()
    config = replace(config, probes=replace(config.probes, rounds=0), train=replace(config.train, epochs=1,
                                                                                   race_epochs=1))
    one = run(domain, config, tmp_path / "one")
    two = run(domain, replace(config, workers=2), tmp_path / "two")
    for name in ("demos.npz", "replays.npz", "test.npz"):
        a, b = (TrajectorySet.load(tmp_path / r / name) for r in ("one", "two"))
        assert np.array_equal(a.states, b.states) and np.array_equal(a.success, b.success)
    assert one["oracle_calls"] == two["oracle_calls"] >= 300
    assert one["mode_overlap"] == two["mode_overlap"]


def test_a_budget_spent_actively_asks_the_oracle_that_often_and_saves_the_uncertainty(tmp_path):
    from modeground.config import with_budget

    domain = NavDomain(generate_task(3, 1))
    config = with_budget(replace(small_config(), test=None), 240, "active", rounds=2, first_share=0.5)
    results = run(domain, config, tmp_path / "run")
    assert results["oracle_calls"] == 240
    assert results["oracle_calls_by_stage"] == {"replays": 120, "probes 1": 60, "probes 2": 60}
    assert results["oracle_seconds"] == pytest.approx(sum(results["oracle_seconds_by_stage"].values()))
    committee = json.loads((tmp_path / "run" / "probes" / "model_1" / "model.json").read_text())
    assert committee["heads"] == config.train.hypotheses  # the aiming model kept every hypothesis
    saved = np.load(tmp_path / "run" / "uncertainty.npz")
    assert saved["demo_entropy"].shape == (4, 100) and saved["grid_entropy"].shape == (200 * 200,)
    assert 0 <= np.nanmin(saved["grid_entropy"]) and np.nanmax(saved["grid_entropy"]) <= np.log(3) + 1e-6
    assert results["uncertainty"]["grid_entropy_max"] == pytest.approx(float(saved["grid_entropy"].max()))


class _NavWithAimedReplays(NavDomain):
    """Ten extra replays of the demonstrations as the domain's aimed ones, fewer to fit a limit."""

    def aimed_replays(self, demos, seed, limit=None):
        count = 10 if limit is None else min(10, limit)
        return {"aimed": self.draw_replays(demos, count, np.random.default_rng(seed))} if count else {}


def test_a_budget_includes_the_domain_s_aimed_replays(tmp_path):
    from modeground.config import with_budget

    domain = _NavWithAimedReplays(generate_task(3, 1))
    config = with_budget(replace(small_config(), test=None), 100, "uniform", aimed_share=0.08)
    results = run(domain, replace(config, ablations=()), tmp_path / "run")
    assert results["oracle_calls_by_stage"] == {"replays": 92, "aimed": 8}  # 8 % of 100, taken from the uniform
    assert results["oracle_calls"] == 100 and results["aimeds"] == 8


def test_outcome_rounds_in_a_domain_that_cannot_foresee_are_refused_before_any_work(tmp_path):
    from modeground.config import with_budget

    domain = NavDomain(generate_task(3, 1))
    domain.foresees_replays = False  # as a simulator: its replays' states are known only once replayed
    config = with_budget(small_config(), 240, "active", rounds=2)
    with pytest.raises(InputError, match="cannot foresee a replay's states"):
        run(domain, replace(config, probes=replace(config.probes, measure="outcome")), tmp_path / "run")
    assert not (tmp_path / "run").exists()
    auto = run_module.aim_measure(domain, config.probes)
    assert auto == "disagreement"  # auto falls back where the domain cannot foresee


def test_held_out_demonstrations_are_new_ones_scored_for_every_method(tmp_path):
    domain, config = NavDomain(generate_task(3, 1)), small_config()
    config = replace(config, probes=replace(config.probes, rounds=0), heldout_demos=3, ablations=("kmeans",),
                     train=replace(config.train, epochs=1, race_epochs=1))
    results = run(domain, config, tmp_path)
    held, demos = (TrajectorySet.load(tmp_path / name) for name in ("heldout_demos.npz", "demos.npz"))
    assert len(held) == results["heldout_demos"] == 3
    assert not np.isin(held.states[:, 0], demos.states[:, 0]).all(-1).any()  # other starts
    assert 0 <= results["heldout_mode_accuracy"] <= 1 and "heldout_mode_accuracy" in results["ablations"]["kmeans"]
