"""The grounding loop end to end: demos -> perturbations -> classifier -> evaluation.

``fit_grounding`` and ``evaluate_grounding`` are what the ``train`` and ``evaluate``
commands call; ``run_nav`` strings everything together for ``modeground run nav``.
"""

from __future__ import annotations

import json
import platform
import resource
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from modeground import __version__
from modeground import plots as shared_plots
from modeground.baselines.kmeans import KMeansSegmenter
from modeground.data import TrajectorySet
from modeground.domains.nav.task import FEATURES, PolygonTask
from modeground.domains.nav.demos import scripted_demos
from modeground.errors import InputError
from modeground.domains.nav.evaluation import mode_miou
from modeground.metrics import label_accuracy, mode_overlap
from modeground.grounding.ablations import ABLATIONS, ablate
from modeground.grounding.model import ModeClassifier
from modeground.domains.nav.probes import boundary_points, boundary_sides
from modeground.grounding.refine import RefineConfig, fine_tune
from modeground.grounding.train import TrainConfig, train_classifier, with_failure_loss
from modeground.io import json_form, with_defaults, write_json_atomic
from modeground.llm.planner import LLMConfig, PlanResult, plan_task
from modeground.domains.nav.perturb import BoundaryProbes, augment
from modeground.domains.nav.policies import PolicyEvalConfig, evaluate_policies
from modeground.domains.nav.rollout import RolloutResult
from modeground.spec import TaskSpec


class Segmenter(Protocol):
    def predict(self, states: np.ndarray) -> np.ndarray: ...


def fit_grounding(spec: TaskSpec, data: TrajectorySet, config: TrainConfig, out: str | Path,
                  ablation: str | None = None, resume: bool = False,
                  progress: Callable[[int, dict], None] | None = None) -> tuple[Segmenter, dict]:
    """Trains the classifier (or the k-means baseline) and saves it in ``out``."""
    out = Path(out)
    spec, data, config = ablate(ablation, spec, data, config)
    data = data.select_features(spec.features)
    if ablation == "kmeans":
        started = time.perf_counter()
        model = KMeansSegmenter(spec.num_modes, config.seed).fit(data.subset(data.success))
        out.mkdir(parents=True, exist_ok=True)
        model.save(out)
        return model, {"train_seconds": time.perf_counter() - started, "num_modes": spec.num_modes}
    model, summary = train_classifier(data, spec.feasibility_matrix(), config, workdir=out, resume=resume,
                                      progress=progress)
    model.save(out)
    summary["num_modes"] = spec.num_modes
    write_json_atomic(out / "train.json", {"config": asdict(config), "spec": spec.to_dict(),
                                            "ablation": ablation, "summary": summary})
    return model, summary


def load_segmenter(directory: str | Path) -> tuple[Segmenter, TaskSpec | None]:
    """A saved classifier or k-means model and, where saved, the spec it was trained with."""
    directory = Path(directory)
    meta_path = directory / "model.json"
    if not meta_path.is_file():
        raise InputError("no model.json here; expected a model directory written by 'modeground train'", str(directory))
    meta = json.loads(meta_path.read_text())
    model = KMeansSegmenter.load(directory, meta) if meta.get("kind") == "kmeans" else ModeClassifier.load(directory)
    spec = None
    if (directory / "train.json").is_file():
        spec = TaskSpec.from_dict(json.loads((directory / "train.json").read_text())["spec"])
    return model, spec


def evaluate_grounding(task: PolygonTask, model: Segmenter, spec: TaskSpec,
                       data: TrajectorySet | None = None, resolution: int = 200) -> dict:
    """Overlap and mIoU on the grid; label accuracy on ``data`` when given."""
    _, _, grid = task.grid(resolution)
    predicted, truth = model.predict(grid), task.true_modes(grid)
    result = {"mode_overlap": mode_overlap(predicted, truth),
              "mode_miou": mode_miou(predicted, truth, task.num_modes)}
    if data is not None:
        modes = model.predict(data.states)
        result["label_accuracy"] = label_accuracy(modes, data.success, spec.feasibility_matrix(), data.lengths)
    return result


def nav_train_config() -> TrainConfig:
    """The training defaults of ``run nav``, for its 4000 replays (docs/nav-measurements.md, "Training, as
    measured"): 2400 updates in 60 epochs of 40 batches (``TrainConfig`` has 6000 for
    1000 trajectories; the boundary probes that follow decide most boundaries, but after 40
    epochs a spill of the goal can outlast them), its race of 400 updates, the success-weight
    ramp over 800, and L_fail in log space at weight 0.5 (``TrainConfig`` keeps the paper's
    L_fail at weight 1)."""
    return with_failure_loss(TrainConfig(epochs=60, race_epochs=10, anneal_epochs=20, warmup_epochs=5), "log")


@dataclass(frozen=True)
class NavRunConfig:
    """Everything ``modeground run nav`` needs to rerun a result (written as config.json)."""

    modes: int = 5
    seed: int = 0
    demos: int = 6
    n_success: int = 2000
    n_fail: int = 2000
    n_test: int = 500
    perturbation: str = "detour"
    train: TrainConfig = field(default_factory=nav_train_config)
    refine: RefineConfig = field(default_factory=RefineConfig)
    llm: LLMConfig = field(default_factory=LLMConfig)
    ablations: bool = False
    policies: bool = False
    policy: PolicyEvalConfig = field(default_factory=PolicyEvalConfig)


def plan_nav(task: PolygonTask, llm: LLMConfig) -> PlanResult:
    """The nav task's spec through the LLM path (the recorded replies by default)."""
    result = plan_task(task.description(), FEATURES, llm.make_backend(), llm.make_cache(), llm.repairs)
    if result.spec.num_modes != task.num_modes:
        raise InputError(f"the plan has {result.spec.num_modes} steps, but the task has {task.num_modes} modes "
                         f"(free space and {task.num_modes - 1} polygons)")
    return result


def run_nav(task: PolygonTask, config: NavRunConfig, out: str | Path, resume: bool = False,
            progress: Callable[[str, int, int], None] | None = None) -> dict:
    """The whole 2D loop in ``out``; returns (and writes) ``results.json``'s content."""
    from modeground.domains.nav import plots

    out = Path(out)
    plan = plan_nav(task, config.llm)
    spec = plan.spec
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", {"task": task.to_dict(), **asdict(config)})
    task.save(out / "task.json")
    spec.save(out / "spec.json")
    (out / "plan_reply.txt").write_text(plan.replies[-1])
    started = time.perf_counter()
    demos = scripted_demos(task, config.demos, seed=config.seed)
    demos.save(out / "demos.npz")
    data, report = augment(demos, task.success, task.bounds, config.n_success, config.n_fail,
                           seed=config.seed, kind=config.perturbation)
    data.save(out / "data.npz")
    half = config.n_test // 2
    test, _ = augment(demos, task.success, task.bounds, half, config.n_test - half,
                      seed=config.seed + 10_000, kind=config.perturbation)
    test.save(out / "test.npz")
    augment_seconds = time.perf_counter() - started

    def tick(name: str):
        return (lambda epoch, stats: progress(name, epoch, config.train.total_epochs)) if progress else None

    model, summary = fit_grounding(spec, data, config.train, out / "model", resume=resume, progress=tick("train"))
    if config.refine.rounds:
        model, summary = _refine(task, spec, demos, data, model, summary, config, out / "model", resume, progress)
    results = {"seed": config.seed, "version": __version__, "modes": task.num_modes,
               **evaluate_grounding(task, model, spec, test),
               "train_seconds": summary["train_seconds"], "augment_seconds": augment_seconds,
               "raw_success_fraction": report.raw_success_fraction,
               "final_losses": summary["final_losses"]}
    if config.refine.rounds:
        results["refine_seconds"] = summary["refine_seconds"]
    _, _, grid = task.grid()
    maps = {"GLiDE": (model.predict(grid), results["mode_overlap"])}
    if config.ablations:
        results["ablations"] = {}
        for name in ABLATIONS:
            ablated, ab_summary = fit_grounding(spec, data, config.train, out / "ablations" / name, ablation=name,
                                                resume=resume, progress=tick(name))
            ab_spec = spec.with_modes_dropped(1) if name == "wrong_feasibility" else spec
            metrics = evaluate_grounding(task, ablated, ab_spec, test)
            results["ablations"][name] = {**metrics, "train_seconds": ab_summary["train_seconds"]}
            maps[name] = (ablated.predict(grid), metrics["mode_overlap"])
    if config.policies:
        results["policies"] = _evaluate_policies(task, model, spec, demos, config, out, maps["GLiDE"][0],
                                                 progress=lambda name: progress(name, 0, 1) if progress else None)
    demo_modes = model.predict(demos.states)
    results["demo_segmentation_accuracy"] = float((demo_modes == task.true_modes(demos.states)).mean())
    results["peak_memory_mb"] = _peak_memory_mb()
    plots.plot_task(task, demos.states, out / "task.png")
    plots.plot_replays(task, data.states, data.success, out / "replays.png")
    plots.plot_mode_map(task, maps["GLiDE"][0], out / "mode_map.png", results["mode_overlap"], results["mode_miou"])
    if len(maps) > 1:
        plots.plot_mode_maps(task, maps, out / "ablations.png")
    shared_plots.plot_method_segmentations(task.true_modes(demos.states), {"GLiDE": demo_modes}, demos.lengths,
                                    task.num_modes, out / "segmentation.png", [m.name for m in spec.modes], len(demos))
    write_json_atomic(out / "results.json", results)
    return results


def _refine(task: PolygonTask, spec: TaskSpec, demos: TrajectorySet, data: TrajectorySet, model: ModeClassifier,
            summary: dict, config: NavRunConfig, out: Path, resume: bool,
            progress: Callable[[str, int, int], None] | None) -> tuple[ModeClassifier, dict]:
    """``config.refine.rounds`` rounds of probes of the classifier's boundaries on the
    evaluation grid's points (no ground truth: only its own predictions and the spec's
    feasibility; :func:`modeground.domains.nav.perturb.perturb_probe`), each followed by
    fine-tuning on every replay so far; the refined model replaces the saved one, and its
    ``train.json`` gains the rounds.  Each finished round leaves its model and record in
    ``out/rounds/round_N/``; ``resume`` takes those instead of repeating them (a round's
    replays follow from the model before it and the seed, so they are drawn again), and
    continues an unfinished round's fine-tuning from its checkpoint (``round_N/fine_tune/``),
    which ends with the same model as an uninterrupted run."""
    started = time.perf_counter()
    xs, ys, grid = task.grid()
    settings = _refine_settings(config)
    if not resume:
        shutil.rmtree(out / "rounds", ignore_errors=True)
    feasibility = spec.feasibility_matrix()
    rounds = []
    for round_ in range(config.refine.rounds):
        round_started = time.perf_counter()
        predicted = model.predict(grid).reshape(len(ys), len(xs))
        probes = BoundaryProbes(boundary_points(predicted, grid), boundary_sides(predicted),
                                model.predict(demos.states), feasibility)
        extra, report = augment(demos, task.success, task.bounds, config.n_success, config.n_fail,
                                seed=config.seed + 20_000 + round_, probes=probes)
        data = TrajectorySet.concatenate([data, extra])
        done = out / "rounds" / f"round_{round_ + 1}"
        finished = _finished_round(done, settings)
        if finished:
            model, record = finished
            rounds.append(record)
            continue
        tick = None if progress is None else (
            lambda epoch, stats, r=round_: progress(f"refine {r + 1}", epoch, config.refine.epochs))
        checkpoint = done / "fine_tune"
        _check_settings(checkpoint / "settings.json", settings)
        write_json_atomic(checkpoint / "settings.json", {"settings": settings})
        model, losses = fine_tune(model, data.select_features(spec.features), feasibility,
                                  config.train, config.refine, progress=tick, workdir=checkpoint, resume=resume)
        rounds.append({"boundary_points": len(probes.points), "replays": len(data),
                       "raw_success_fraction": report.raw_success_fraction,
                       "seconds": time.perf_counter() - round_started, "final_losses": losses})
        model.save(done)
        write_json_atomic(done / "round.json", {"settings": settings, "record": rounds[-1]})
        shutil.rmtree(checkpoint)
    model.save(out)
    seconds = time.perf_counter() - started  # this call's, as train_seconds is the resumed training's
    trained = json.loads((out / "train.json").read_text())
    write_json_atomic(out / "train.json", {**trained, "refine": {"config": asdict(config.refine), "rounds": rounds}})
    return model, {**summary, "train_seconds": summary["train_seconds"] + seconds, "refine_seconds": seconds,
                   "final_losses": rounds[-1]["final_losses"]}


def _refine_settings(config: NavRunConfig) -> dict:
    """The settings a refinement round's result follows from, as ``round.json`` holds them."""
    return json_form({key: value for key, value in asdict(config).items() if key in (
        "seed", "demos", "n_success", "n_fail", "perturbation", "train", "refine")})


def _finished_round(directory: Path, settings: dict) -> tuple[ModeClassifier, dict] | None:
    """The model and record a finished round left in ``directory``, or None."""
    if not (directory / "round.json").is_file():
        return None
    record = _check_settings(directory / "round.json", settings)["record"]
    return ModeClassifier.load(directory), record


def _check_settings(path: Path, settings: dict) -> dict:
    """What ``path`` saved (a finished round's ``round.json`` or an unfinished one's
    ``settings.json``; empty if there is none), refusing a resume with other settings."""
    if not path.is_file():
        return {}
    saved = json.loads(path.read_text())
    if with_defaults(saved["settings"], _refine_settings(NavRunConfig())) != settings:
        raise InputError("the saved refinement rounds were made with other settings; "
                         "rerun without --resume or with the same settings", str(path.parent))
    return saved


def _evaluate_policies(task: PolygonTask, model, spec: TaskSpec, demos: TrajectorySet, config: NavRunConfig,
                       out: Path, predicted_map: np.ndarray, progress) -> dict:
    """The ``policies`` block; plots of the success rates and of each method's first
    failing perturbed episode (or its first episode, when none failed)."""
    from modeground.domains.nav import plots

    block, runs = evaluate_policies(task, model, spec, demos.states, config.policy, config.seed, progress=progress)
    shared_plots.plot_policy_success(block, out / "policies.png")
    for name, run in runs.items():
        failed = [f.episode for f in run.failures if f.episode < len(run.trajectories)]  # recorded ones
        plot_rollout_episode(task, model, spec, run, failed[0] if failed else 0, out / f"episode_{name}.png",
                             predicted_map, name)
    return block


def plot_rollout_episode(task: PolygonTask, model, spec: TaskSpec, run: RolloutResult, episode: int,
                         path: str | Path, predicted_map: np.ndarray, policy: str) -> None:
    """Recorded episode ``episode`` of ``run`` over the classifier's map, titled with its
    failure's explanation (or its success)."""
    from modeground.domains.nav import plots

    failure = next((f for f in run.failures if f.episode == episode), None)
    states = run.trajectories[episode, : run.lengths[episode]]
    title = failure.text([m.name for m in spec.modes], spec.feasibility_matrix()) if failure \
        else f"{policy}: episode {episode} reached the goal"
    step = failure.step if failure and not failure.timeout else None
    plots.plot_episode(task, states, model.predict(states), path, title, step, predicted_map)


def _peak_memory_mb() -> float:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024 * 1024) if platform.system() == "Darwin" else peak / 1024
