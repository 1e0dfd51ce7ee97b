"""``modeground run robosuite``: the grounding loop on Lift, Can or Square end to end.

Scripted demonstrations -> the LLM's spec (recorded replies by default) -> perturbed
replays in a pool of simulators -> (optionally) rounds of release probes at a trained
classifier's boundaries -> the classifier with the dynamics loss and the Table 2
ablations -> per-sample mode accuracy against the appendix's rules. Every stage
writes its result into the run directory and a rerun picks up what is there.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from modeground import __version__
from modeground import plots as shared_plots
from modeground.domains.robosuite.dataset import episode_to_trajectory, load_episodes, to_trajectory_set, true_modes
from modeground.domains.robosuite.episode import Episode
from modeground.domains.robosuite.generate import PART_SIZE, replay_plan
from modeground.domains.robosuite.probes import ProbeConfig, plan_push_releases, plan_release_probes
from modeground.domains.robosuite.replay import Path as ReplayPath
from modeground.domains.robosuite.replay import ReplayConfig, plan_replays
from modeground.domains.robosuite.scripted import scripted_demo
from modeground.domains.robosuite.sim import ManipulationSim
from modeground.domains.robosuite.tasks import ManipulationTask, get_task
from modeground.errors import InputError
from modeground.metrics import mode_accuracy
from modeground.grounding.ablations import MANIPULATION_ABLATIONS, ablate
from modeground.grounding.losses import LossWeights
from modeground.grounding.train import TrainConfig
from modeground.io import json_form, read_json, write_json_atomic
from modeground.llm.planner import LLMConfig, plan_task
from modeground.pipeline import _peak_memory_mb, fit_grounding
from modeground.domains.robosuite.robomimic import write_trajectories


def manipulation_train_config(push_releases: int = 0) -> TrainConfig:
    """The training defaults for manipulation (docs/manipulation-measurements.md): the dynamics loss
    (lambda_d 15; 10 before replays ended at success, "Replays end when the task is done")
    places the reach/contact boundary that no success label constrains;
    the outcome loss places the modes where letting go succeeds, at weight 3 where the
    run trains on push releases (``push_releases`` per demonstration), whose outcomes must
    outweigh the dynamics term's pull on the placing boundary, else 1; the initial-mode
    prior on training states keeps unconstrained states in mode 0; a failure may end
    outside the final mode (a dropped object); the race keeps the hypothesis with the
    lowest training loss, dynamics and outcomes included; two restarts, the lower final
    loss kept, since a race can keep a merged grounding (docs/manipulation-measurements.md,
    "Restarts"; a third restart kept a shifted grounding on Can 1: "Push releases on by default for Square")."""
    return TrainConfig(epochs=200, race_epochs=30, anneal_epochs=30, batch_size=50, failures_keep_final=False,
                       prior_on_states=True, race_by="loss", restarts=2,
                       weights=LossWeights(success=300.0, failure=1.0, init_final=1.0, dynamics=15.0,
                                           initial_mode_prior=0.3, outcome=3.0 if push_releases else 1.0))


@dataclass(frozen=True)
class ManipulationRunConfig:
    """Everything ``modeground run robosuite`` needs to rerun a result (written as config.json)."""

    task: str = "lift"
    seed: int = 0
    demos: int = 10
    replays: int = 200
    workers: int = 2
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    probes: ProbeConfig = field(default_factory=ProbeConfig)
    train: TrainConfig = field(default_factory=manipulation_train_config)
    llm: LLMConfig = field(default_factory=LLMConfig)

    @classmethod
    def for_task(cls, task: str, seed: int = 0, push_releases: int | None = None, **fields) -> "ManipulationRunConfig":
        """The command's defaults for ``task``: its own push releases (``ManipulationTask.push_releases``)
        unless ``push_releases`` is given, which set ``probes.push_releases`` (``probes``' other
        settings are kept), and the training that goes with them, at ``seed``."""
        push = get_task(task).push_releases if push_releases is None else push_releases
        probes = replace(fields.pop("probes", ProbeConfig()), push_releases=push)
        return cls(task=task, seed=seed, probes=probes, train=replace(manipulation_train_config(push), seed=seed),
                   **fields)


def record_demos(sim: ManipulationSim, count: int, seed: int, max_tries: int = 3) -> tuple[list[Episode], int]:
    """``count`` successful scripted demonstrations and how many attempts they took."""
    demos, attempt = [], 0
    while len(demos) < count:
        if attempt >= max_tries * count:
            raise InputError(f"the scripted {sim.task.name} demonstrator succeeded {len(demos)} times "
                             f"in {attempt} attempts")
        episode = scripted_demo(sim, seed * 100_000 + attempt)
        attempt += 1
        if episode.success:
            demos.append(episode)
    return demos, attempt


def plan_manipulation(task: ManipulationTask, llm: LLMConfig):
    """The task's spec through the LLM path (the recorded replies by default)."""
    names = tuple(name for name, _ in task.features)
    result = plan_task(task.description, names, llm.make_backend(), llm.make_cache(), llm.repairs)
    if result.spec.num_modes != task.num_modes:
        raise InputError(f"the plan has {result.spec.num_modes} steps, but the ground truth of {task.name} "
                         f"has {task.num_modes} modes")
    return result


class StageLog:
    """What each stage of a resumable run took, kept in ``stages.json`` across sessions.

    ``{stage: {"seconds": s, ...}}``. Each session adds the seconds it spent on a stage,
    saved as it goes, so a rerun that finds the work done reports what it took then (not
    the zero of reading it back), and a resumed stage its sessions' time together (less
    the work an interruption lost, which was done again)."""

    def __init__(self, path: Path):
        self.path = path
        self.stages: dict[str, dict] = read_json(path) if path.is_file() else {}

    def add(self, stage: str, seconds: float, **facts) -> None:
        entry = self.stages.setdefault(stage, {"seconds": 0.0})
        entry.update(facts, seconds=entry["seconds"] + seconds)
        write_json_atomic(self.path, self.stages)

    def get(self, stage: str, key: str = "seconds"):
        """The recorded value, or None for work done before there was a log."""
        return self.stages.get(stage, {}).get(key)


def _demos(sim: ManipulationSim, config: ManipulationRunConfig, out: Path, log: StageLog) -> list[Episode]:
    """The run's demonstrations (recorded once, then read back)."""
    path = out / "demos.hdf5"
    if path.is_file():
        return load_episodes(sim.task, path)
    started = time.perf_counter()
    demos, attempts = record_demos(sim, config.demos, config.seed)
    write_trajectories(path, [episode_to_trajectory(sim.task, d, sim.model_xml()) for d in demos], sim.env_args())
    log.add("demos", time.perf_counter() - started, attempts=attempts)
    return demos


def _replays(sim: ManipulationSim, demos: list[Episode], config: ManipulationRunConfig, out: Path,
             log: StageLog, progress) -> list[Episode]:
    """The run's replays: read back when complete, else generated (resuming any parts)."""
    path = out / "replays.hdf5"
    if path.is_file():
        return load_episodes(sim.task, path)
    paths = [ReplayPath.of(sim.task, d) for d in demos]
    plan = plan_replays(paths, config.replays, sim.scene.table_z, replace(config.replay, seed=config.seed))
    return _replay_stage(sim, paths, plan, path, config, log, "replays", progress)


def _replay_stage(sim: ManipulationSim, paths: list[ReplayPath], plan: list, path: Path,
                  config: ManipulationRunConfig, log: StageLog, stage: str, progress) -> list[Episode]:
    """``plan`` replayed into ``path`` (resuming any parts), its seconds logged as ``stage``."""
    started = logged = time.perf_counter()
    finished: list[bool] = []

    def count(episode: Episode) -> None:
        nonlocal logged
        finished.append(episode.success)
        if len(finished) % PART_SIZE == 0:
            log.add(stage, time.perf_counter() - logged)
            logged = time.perf_counter()
        if progress:
            rate = len(finished) / max(time.perf_counter() - started, 1e-9)
            progress(stage, len(finished), len(plan), f"{rate:.2f} replays/s, {np.mean(finished):.0%} succeeded")

    replays = replay_plan(sim, paths, plan, path, replace(config.replay, seed=config.seed), config.workers,
                          progress=count)
    log.add(stage, time.perf_counter() - logged)
    return replays


def push_release_file(out: Path) -> Path:
    """Where the run in ``out`` keeps its push releases, when its ``probes.push_releases`` asks for them."""
    return out / "probes" / "push.hdf5"


def _push_releases(sim: ManipulationSim, demos: list[Episode], config: ManipulationRunConfig, out: Path,
                   log: StageLog, progress) -> list[Episode]:
    """``config.probes.push_releases`` push releases per demonstration at the end of its
    hold (:func:`probes.plan_push_releases`), in :func:`push_release_file`; read back when complete."""
    if not config.probes.push_releases:
        return []
    path = push_release_file(out)
    if path.is_file():
        return load_episodes(sim.task, path)
    paths = [ReplayPath.of(sim.task, d) for d in demos]
    plan = plan_push_releases(paths, config.probes, config.replay, seed=(config.seed, 0))
    if not plan:  # no demonstration holds the object; as in _probes, nothing to replay
        return []
    return _replay_stage(sim, paths, plan, path, config, log, "push releases", progress)


def _probes(sim: ManipulationSim, spec, demos: list[Episode], replays: list[Episode],
            config: ManipulationRunConfig, out: Path, log: StageLog, progress) -> list[Episode]:
    """``config.probes.rounds`` rounds, each: GLiDE trained on the demonstrations, replays
    and earlier rounds' probes (``out/probes/model_R``), then release probes at its mode
    changes in each demonstration (:func:`probes.plan_release_probes`) replayed into
    ``out/probes/round_R.hdf5``; every finished round is read back. Returns all probes."""
    task, probes = sim.task, []
    demo_states = to_trajectory_set(task, demos).select_features(spec.features).states
    paths = [ReplayPath.of(task, d) for d in demos]
    for round_ in range(1, config.probes.rounds + 1):
        path = out / "probes" / f"round_{round_}.hdf5"
        if not path.is_file():
            tick = (lambda e, s, r=round_: progress(f"probes {r}: GLiDE", e, config.train.total_epochs)) if progress else None
            model, _ = fit_grounding(spec, to_trajectory_set(task, demos + replays + probes), config.train,
                                     out / "probes" / f"model_{round_}", resume=True, progress=tick)
            plan = plan_release_probes(paths, model.predict(demo_states), config.probes,
                                       config.replay.gripper_steps, seed=(config.seed, round_))
            if plan:  # none where no mode changes while an object is held; the round is redone, cheaply
                _replay_stage(sim, paths, plan, path, config, log, f"probes {round_}", progress)
        if path.is_file():
            probes += load_episodes(task, path)
    return probes


def _check_probe_settings(out: Path, config: ManipulationRunConfig) -> None:
    """Refuses a folder whose models were trained with other probe settings. They saw other
    trajectories, and a training state saved before states recorded their trajectories'
    digest (``Trainer``) would resume on these unchecked."""
    previous = out / "config.json"
    if previous.is_file() and (out / "model").exists():
        # a folder written before probes, or before one of their settings, had none of them
        saved = {**asdict(ProbeConfig()), **read_json(previous).get("probes", {})}
        if saved != asdict(config.probes):
            raise InputError(f"the models here were trained with other probe settings ({saved}); "
                             "use another '--out' or the same settings", str(out))


# replay settings added since a folder was written, at the value that gives its replays'
# behaviour (not today's default): they were made without it
REPLAY_SETTINGS_BEFORE = {"success_hold": None}


def _check_replay_settings(out: Path, config: ManipulationRunConfig) -> None:
    """Refuses a folder whose replays were made with other replay settings: complete replay
    files are read back as they are, and would stand for replays these settings make otherwise."""
    previous = out / "config.json"
    made = [f for f in (out / "replays.hdf5", push_release_file(out)) if f.is_file()]
    if previous.is_file() and made:
        saved = {**json_form(ReplayConfig()), **REPLAY_SETTINGS_BEFORE, **read_json(previous).get("replay", {})}
        if saved != json_form(config.replay):
            raise InputError(f"the replays here ({', '.join(f.name for f in made)}) were made with other replay "
                             f"settings ({saved}); use another '--out' or the same settings", str(out))


def run_manipulation(config: ManipulationRunConfig, out: str | Path,
                     progress: Callable[..., None] | None = None) -> dict:
    """The whole loop in ``out``; returns (and writes) ``results.json``'s content.
    ``progress(stage, done, total[, note])`` reports replays and training epochs."""
    from modeground.domains.nav import plots

    out = Path(out)
    task = get_task(config.task)
    plan = plan_manipulation(task, config.llm)
    spec = plan.spec
    out.mkdir(parents=True, exist_ok=True)
    _check_probe_settings(out, config)
    _check_replay_settings(out, config)
    write_json_atomic(out / "config.json", asdict(config))
    spec.save(out / "spec.json")
    (out / "plan_reply.txt").write_text(plan.replies[-1])
    sim = ManipulationSim(task)
    log = StageLog(out / "stages.json")
    demos = _demos(sim, config, out, log)
    replays = _replays(sim, demos, config, out, log, progress)
    for name, have, want in (("demonstrations", len(demos), config.demos), ("replays", len(replays), config.replays)):
        if have != want:
            raise InputError(f"the run directory holds {have} {name}, but {want} were asked for; "
                             "use another '--out' or the same settings", str(out))
    results = {"task": task.name, "seed": config.seed, "version": __version__, "demos": len(demos),
               "demo_attempts": log.get("demos", "attempts"), "replays": len(replays),
               "replay_success_fraction": float(np.mean([r.success for r in replays])),
               "replay_seconds": log.get("replays"), "demo_seconds": log.get("demos"),
               "replay_steps": int(sum(len(r) for r in replays))}
    pushes = _push_releases(sim, demos, config, out, log, progress)
    if config.probes.push_releases:
        results.update(push_releases=len(pushes),
                       push_release_success_fraction=float(np.mean([p.success for p in pushes])) if pushes else None,
                       push_release_seconds=log.get("push releases"))
    replays = replays + pushes  # from here on, the push releases are trained on as replays are
    probes = _probes(sim, spec, demos, replays, config, out, log, progress)
    if config.probes.rounds:
        results.update(probes=len(probes),
                       probe_success_fraction=float(np.mean([p.success for p in probes])) if probes else None,
                       probe_seconds=sum(log.get(f"probes {r}") or 0.0 for r in range(1, config.probes.rounds + 1)))
    demo_set, truth = to_trajectory_set(task, demos), true_modes(task, sim.scene, demos)
    predictions = _grounding_table(spec, to_trajectory_set(task, demos + replays + probes), demo_set, truth, config,
                                   out, results, progress)
    results["peak_memory_mb"] = _peak_memory_mb()
    shared_plots.plot_method_segmentations(truth, predictions, demo_set.lengths, task.num_modes,
                                    out / "segmentation.png", [m.name for m in spec.modes])
    write_json_atomic(out / "results.json", results)
    return results


def _grounding_table(spec, data, demo_set, truth: np.ndarray, config: ManipulationRunConfig, out: Path,
                     results: dict, progress) -> dict[str, np.ndarray]:
    """Trains GLiDE and each ablation (resuming), fills ``results``' ``mode_accuracy`` and
    ``ablations``; returns each method's predicted modes of the demonstrations ``(N, T)``."""
    predictions = {}
    for name in (None, *MANIPULATION_ABLATIONS):
        label = name or "GLiDE"
        tick = (lambda e, s, label=label: progress(label, e, config.train.total_epochs)) if progress else None
        model, summary = fit_grounding(spec, data, config.train, out / ("model" if name is None else f"ablations/{name}"),
                                       ablation=name, resume=True, progress=tick)
        features = ablate(name, spec, demo_set, config.train)[0].features  # the features this model was fit on
        predictions[label] = model.predict(demo_set.select_features(features).states)
        accuracy = mode_accuracy(predictions[label], truth, demo_set.lengths)
        if name is None:
            results.update(mode_accuracy=accuracy, train_seconds=summary["train_seconds"],
                           final_losses=summary.get("final_losses"))
        else:
            results.setdefault("ablations", {})[name] = {"mode_accuracy": accuracy,
                                                        "train_seconds": summary["train_seconds"]}
    return predictions
