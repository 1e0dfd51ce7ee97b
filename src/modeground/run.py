"""The one run loop, the same for every domain:

plan -> demonstrations -> counterfactual replays (and replays aimed by the domain) ->
probe rounds -> training -> ablations -> evaluation -> ``results.json``, ``config.json``,
plots.

Every stage leaves its result in the run folder and a rerun with the same folder takes
what is there: finished files are read back, unfinished replays and trainings resume.
A folder made with other settings is refused, with the setting named
(:func:`check_run_folder`). Random draws come from named streams of the seed
(:func:`stream`), so adding a stage never shifts the draws of another.
"""

from __future__ import annotations

import json
import shutil
import time
import zlib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from modeground import __version__, plots
from modeground.config import ProbeRounds, ReplayBudget, RunConfig
from modeground.data import TrajectorySet
from modeground.domain import Domain, column_names
from modeground.errors import InputError
from modeground.execute import Executor, chunks, replay_to_file
from modeground.grounding.ablations import check_ablation
from modeground.grounding.fit import Grounding, fit_grounding, load_segmenter, training_epochs, training_with_camera
from modeground.grounding.refine import fine_tune
from modeground.grounding.train import TrainConfig, control_features
from modeground.grounding.uncertainty import Classifier
from modeground.io import atomic_path, json_form, read_json, with_defaults, write_json_atomic
from modeground.llm.planner import plan_task
from modeground.memory import MemorySampler, peak_memory_mb
from modeground.metrics import label_accuracy, mode_accuracy
from modeground.report import write_report
from modeground.segmented import FILE_NAME as SEGMENTED_FILE
from modeground.segmented import SegmentedDemos
from modeground.spec import TaskSpec

Progress = Callable[..., None]  # progress(stage, done, total[, note])


# settings that change how a run is carried out, not what it computes
UNCHECKED_SETTINGS = ("workers", "executor", "address", "ablations", "heldout_demos", "llm", "part_size")
HELDOUT_SEED_OFFSET = 1_000_000  # held-out demonstrations of seed S are made from seed S + this


def stream(seed: int, name: str, index: int = 0) -> np.random.Generator:
    """The run's random stream ``name`` (``index``: a round). ``"replays"`` is the seed's own
    stream, as it has always been, so the first round's replays stay those measured."""
    if name == "replays":
        return np.random.default_rng(seed)
    return np.random.default_rng([seed, zlib.crc32(name.encode()), index])


class StageLog:
    """What each stage took, kept in ``stages.json`` across sessions: ``{stage: {"seconds":
    s, ...}}``. Each session adds the seconds it spent, saved as it goes, so a rerun that
    finds the work done reports what it took then, and a resumed stage its sessions' time
    together."""

    def __init__(self, path: Path):
        self.path = path
        self.stages: dict[str, dict] = read_json(path) if path.is_file() else {}

    def add(self, stage: str, seconds: float, **facts) -> None:
        entry = self.stages.setdefault(stage, {"seconds": 0.0})
        entry.update(facts, seconds=entry["seconds"] + seconds)
        write_json_atomic(self.path, self.stages)

    def get(self, stage: str, key: str = "seconds"):
        return self.stages.get(stage, {}).get(key)


@dataclass
class RunState:
    """What the loop has made so far; a domain's :meth:`Domain.extra_results` reads it."""

    domain: Domain
    config: RunConfig
    out: Path
    spec: TaskSpec
    log: StageLog
    executor: Executor
    progress: Progress | None = None
    demos: object = None
    data: TrajectorySet | None = None          # everything trained on
    test: TrajectorySet | None = None
    grounding: Grounding | None = None
    results: dict = field(default_factory=dict)

    def tick(self, stage: str, total: int):
        if self.progress is None:
            return None
        return lambda epoch, stats: self.progress(stage, epoch, total)


def run(domain: Domain, config: RunConfig, out: str | Path, progress: Progress | None = None,
        spec: TaskSpec | None = None) -> dict:
    """The whole loop in ``out``; returns (and writes) ``results.json``'s content. ``spec``:
    the task spec to use, instead of ``config.spec_file`` or asking the LLM."""
    for name in config.ablations:
        check_ablation(name)
    check_sampling(domain, config)
    out = Path(out)
    if spec is None:
        spec, reply = plan(domain, config)
    else:
        domain.check_plan(spec)
        reply = None
    check_run_folder(out, domain, config, spec)
    demos_path = out / f"demos{domain.record_suffix}"
    given = domain.load_demonstrations(Path(config.demos_file)) if config.demos_file and not demos_path.is_file() \
        else None  # read before anything is written, so that a bad file leaves no folder behind
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", run_settings(domain, config))
    spec.save(out / "spec.json")
    domain.save_task(out)
    if reply is not None:
        (out / "plan_reply.txt").write_text(reply)
    state = RunState(domain, config, out, spec, StageLog(out / "stages.json"),
                     Executor(config.workers, config.executor, config.address), progress)
    state.results = {"domain": domain.name, "seed": config.seed, "version": __version__}
    with MemorySampler() as memory:
        state.demos = _demonstrations(state, given)
        state.data = _replays(state)
        state.test = _test_replays(state)
        _aimed_replays(state)
        _train_with_probes(state)
        methods = _ablations(state)
        _evaluate(state, methods)
        state.results.update(domain.extra_results(state))
    state.results.update(oracle_costs(state.log))
    state.results["peak_memory_mb"] = peak_memory_mb()
    state.results["peak_memory_with_workers_mb"] = memory.peak_mb
    write_json_atomic(out / "results.json", state.results)
    write_report(out)
    return state.results


def oracle_costs(log: StageLog) -> dict:
    """Every labelled replay the run asked for (those a balanced budget left out, and the
    held-out ``test`` replays, included) and the seconds their stages took, by stage too."""
    calls = {name: stage["oracle_calls"] for name, stage in log.stages.items() if stage.get("oracle_calls")}
    seconds = {name: log.stages[name]["seconds"] for name in calls}
    return {"oracle_calls": sum(calls.values()), "oracle_seconds": sum(seconds.values()),
            "oracle_calls_by_stage": calls, "oracle_seconds_by_stage": seconds}


def plan(domain: Domain, config: RunConfig) -> tuple[TaskSpec, str | None]:
    """The task spec: from ``config.spec_file``, else through the LLM path (the recorded
    replies by default); the reply it was parsed from, if any."""
    if config.spec_file:
        spec = TaskSpec.load(config.spec_file)
        reply = None
    else:
        result = plan_task(domain.description, [f.name for f in domain.features], config.llm.make_backend(),
                           config.llm.make_cache(), config.llm.repairs,
                           descriptions={f.name: f.description for f in domain.features if f.description})
        spec, reply = result.spec, result.replies[-1]
    domain.check_plan(spec)
    return spec, reply


def run_settings(domain: Domain, config: RunConfig) -> dict:
    """``config.json``: the domain, its settings and the loop's."""
    return json_form({"domain": domain.name, "domain_settings": domain.settings(), **asdict(config)})


def check_run_folder(out: Path, domain: Domain, config: RunConfig, spec: TaskSpec) -> None:
    """Refuses to continue in ``out`` a run made with other settings (or another plan),
    naming the first setting that differs; settings added since the folder was written
    count at their defaults."""
    saved_path = out / "config.json"
    if not saved_path.is_file():
        if (out / "results.json").is_file() or (out / "model").exists():
            raise InputError("this run folder has no config.json to check its settings against; use another "
                             "'--out'", str(out))
        return
    saved = read_json(saved_path)
    if "domain" not in saved:
        raise InputError("this run folder was written by an earlier version of modeground, whose settings "
                         "cannot be checked; use another '--out'", str(out))
    now = run_settings(domain, config)
    saved = with_defaults(saved, now)
    unchecked = (*UNCHECKED_SETTINGS, *(f"domain_settings.{k}" for k in domain.evaluation_settings))
    for key, (was, new) in _differences(saved, now):
        if not any(key == u or key.startswith(f"{u}.") for u in unchecked):
            raise InputError(f"the run here was made with the setting '{key}' = {json.dumps(was)}, not "
                             f"{json.dumps(new)}; rerun with the same settings or use another '--out'", str(out))
    if (out / "spec.json").is_file() and TaskSpec.load(out / "spec.json").to_dict() != spec.to_dict():
        raise InputError("the run here was made with another plan (spec.json); rerun with the same plan or use "
                         "another '--out'", str(out))


def _differences(saved, now, prefix: str = ""):
    if isinstance(saved, dict) and isinstance(now, dict):
        for key in sorted(set(saved) | set(now)):
            yield from _differences(saved.get(key), now.get(key), f"{prefix}{key}.")
    elif saved != now:
        yield prefix.rstrip("."), (saved, now)


def _demonstrations(state: RunState, given=None):
    """The run's demonstrations: ``given`` (read from ``demos_file``) or recorded, saved
    once, then read back."""
    domain, config = state.domain, state.config
    path = state.out / f"demos{domain.record_suffix}"
    if path.is_file():
        return domain.load_records(path)
    started = time.perf_counter()
    demos = given if given is not None else domain.demonstrations(config.demos, config.seed)
    domain.save_records(demos, path)
    state.log.add("demos", time.perf_counter() - started)
    return demos


def _replays(state: RunState) -> TrajectorySet:
    """The first round: ``config.replays`` perturbed replays of the demonstrations (under a
    budget, less the domain's aimed replays); returns what is trained on (the demonstrations
    first, where ``config.train_on_demos``)."""
    domain, demos, config = state.domain, state.demos, state.config
    budget = config.replays
    if config.budget is not None:  # the aimed replays are the budget's too
        budget = replace(budget, count=budget.count - sum(map(len, _aimed_draws(state).values())))
    records = collect(state, "replays", lambda n, rng: domain.draw_replays(demos, n, rng), budget,
                      stream(config.seed, "replays"), state.out / f"replays{domain.record_suffix}")
    data, demo_set = domain.trajectories(records), domain.trajectories(demos)
    trained = TrajectorySet.concatenate([demo_set, data]) if config.train_on_demos else data
    state.results.update(replays=len(data), replay_success_fraction=float(data.success.mean()),
                         replay_steps=int(data.lengths.sum()), demos=len(demo_set),
                         demo_seconds=state.log.get("demos"), replay_seconds=state.log.get("replays"))
    if config.replays.count is None:
        state.results["raw_success_fraction"] = state.log.get("replays", "raw_success_fraction")
    return trained


def _heldout_demonstrations(state: RunState) -> tuple[TrajectorySet, np.ndarray]:
    """``config.heldout_demos`` demonstrations made from another seed (saved once, then read
    back) and their true modes."""
    domain, config = state.domain, state.config
    path = state.out / f"heldout_demos{domain.record_suffix}"
    if path.is_file():
        demos = domain.load_records(path)
    else:
        demos = domain.demonstrations(config.heldout_demos, config.seed + HELDOUT_SEED_OFFSET)
        domain.save_records(demos, path)
    held_set = domain.trajectories(demos)
    state.results["heldout_demos"] = len(held_set)
    return held_set, domain.ground_truth().modes(demos)


def _test_replays(state: RunState) -> TrajectorySet | None:
    """Held-out replays, drawn as the first round's are, for label accuracy."""
    domain, demos, config = state.domain, state.demos, state.config
    if config.test is None:
        return None
    records = collect(state, "test", lambda n, rng: domain.draw_replays(demos, n, rng), config.test,
                      stream(config.seed, "test"), state.out / f"test{domain.record_suffix}")
    return domain.trajectories(records)


def _aimed_replays(state: RunState) -> None:
    """The domain's replays aimed before any training (:meth:`Domain.aimed_replays`), each
    trained on with the replays."""
    domain = state.domain
    for name, draws in _aimed_draws(state).items():
        path = state.out / "probes" / f"{name}{domain.record_suffix}"
        records = collect(state, name, lambda count, rng, draws=draws: draws, None, None, path)
        aimed = domain.trajectories(records) if records is not None else None
        state.results.update({f"{name}s": 0 if aimed is None else len(aimed),
                              f"{name}_success_fraction": None if aimed is None else float(aimed.success.mean()),
                              f"{name}_seconds": state.log.get(name)})
        if aimed is not None:
            state.data = TrajectorySet.concatenate([state.data, aimed])


def _aimed_draws(state: RunState) -> dict[str, Sequence]:
    return state.domain.aimed_replays(state.demos, state.config.seed, state.config.aimed_limit)


def collect(state: RunState, stage: str, draw: Callable[[int | None, np.random.Generator], Sequence],
            budget: ReplayBudget | None, rng: np.random.Generator | None, path: Path):
    """A stage's labelled replays in ``path`` (read back when it is there): ``budget.count``
    (or, for None, as many as ``draw`` makes) replayed into the file by parts, resumably;
    or ``budget.successes`` and ``budget.failures`` collected in batches."""
    domain = state.domain
    if path.is_file():
        return domain.load_records(path)
    if budget is None or budget.count is not None:
        draws = draw(None if budget is None else budget.count, rng)
        if not len(draws):
            return None
        records = _replay_file(state, stage, draws, path)
        state.log.add(stage, 0.0, oracle_calls=len(draws))
        return records
    started = time.perf_counter()
    tick = (lambda done, total, note: state.progress(stage, done, total, note)) if state.progress else None
    records, tried, succeeded = collect_balanced(domain, state.demos, draw, budget, rng, state.executor, tick)
    domain.save_records(records, path)
    state.log.add(stage, time.perf_counter() - started, oracle_calls=tried, raw_success_fraction=succeeded / tried)
    return records


def _replay_file(state: RunState, stage: str, draws: Sequence, path: Path):
    """``draws`` replayed into ``path`` by parts, its seconds logged as ``stage``."""
    started = logged = time.perf_counter()
    finished: list[bool] = []

    def count(records) -> None:
        nonlocal logged
        finished.extend(state.domain.trajectories(records).success.tolist())
        state.log.add(stage, time.perf_counter() - logged)
        logged = time.perf_counter()
        if state.progress:
            rate = len(finished) / max(time.perf_counter() - started, 1e-9)
            state.progress(stage, len(finished), len(draws), f"{rate:.2f} replays/s, {np.mean(finished):.0%} succeeded")

    records = replay_to_file(state.domain, state.demos, draws, path, state.executor, state.config.part_size, count)
    state.log.add(stage, time.perf_counter() - logged)
    return records


def collect_balanced(domain: Domain, demos, draw: Callable[[int, np.random.Generator], Sequence],
                     budget: ReplayBudget, rng: np.random.Generator, executor: Executor,
                     progress: Callable[[int, int, str], None] | None = None):
    """Batches of draws until ``budget.successes`` and ``budget.failures`` are in hand; the
    kept replays in an order drawn from ``rng``, how many were tried and how many succeeded."""
    want = (budget.successes, budget.failures)
    kept: tuple[list, list] = ([], [])
    have, tried, succeeded = [0, 0], 0, 0
    while have[0] < want[0] or have[1] < want[1]:
        draws = draw(budget.batch, rng)
        parts = chunks(draws, -(-len(draws) // executor.workers))
        records = domain.join(list(executor.map(domain, demos, parts)))
        labels = domain.trajectories(records).success
        tried, succeeded = tried + len(labels), succeeded + int(labels.sum())
        for side, rows in enumerate((np.flatnonzero(labels), np.flatnonzero(~labels))):
            rows = rows[: max(0, want[side] - have[side])]
            kept[side].append(domain.select(records, rows))
            have[side] += len(rows)
        if progress:
            progress(min(have[0], want[0]) + min(have[1], want[1]), sum(want),
                     f"{tried} replays, {succeeded / tried:.0%} succeeded")
        if tried > 200 * sum(want) + 10 * budget.batch:
            raise RuntimeError(f"after {tried} replays only {have[0]} successes and {have[1]} failures")
    records = domain.join(kept[0] + kept[1])
    return domain.select(records, rng.permutation(sum(have))), tried, succeeded


def _train_with_probes(state: RunState) -> None:
    """GLiDE in ``out/model``, with ``config.probes.rounds`` probe rounds."""
    rounds = state.config.probes
    if rounds.rounds and rounds.training == "fine_tune":
        _train(state)
        _fine_tune_rounds(state)
        return
    if rounds.rounds:
        _retrain_rounds(state)
    _train(state)


def _train(state: RunState) -> None:
    config, camera = state.config, state.domain.camera()
    state.grounding, summary = fit_grounding(state.spec, state.data, config.train, state.out / "model", resume=True,
                                             progress=state.tick("GLiDE", training_epochs(config.train, state.spec,
                                                                                          camera)),
                                             camera=camera)
    state.results.update(train_seconds=summary["train_seconds"], final_losses=summary.get("final_losses"))


def _probe_round(state: RunState, round_: int, grounding: Grounding | None) -> TrajectorySet | None:
    """Round ``round_``'s probes of ``grounding``, replayed into ``out/probes/round_R``
    (read back when there); None where the domain aims none."""
    domain, config = state.domain, state.config
    path = state.out / "probes" / f"round_{round_}{domain.record_suffix}"
    if path.is_file():
        return domain.trajectories(domain.load_records(path))
    drawer = _aim(state, grounding)
    records = collect(state, f"probes {round_}", drawer, config.probes.budget, stream(config.seed, "probes", round_),
                      path)
    return None if records is None else domain.trajectories(records)


def _aim(state: RunState, grounding: Grounding):
    """The drawer ``(count, rng) -> draws`` of a round's replays, aimed by ``grounding`` as
    the probe rounds' ``aim`` and ``measure`` say."""
    rounds, domain, demos = state.config.probes, state.domain, state.demos
    if rounds.aim == "boundary":
        return domain.probes(grounding.predict, state.spec, demos)
    measure = aim_measure(domain, rounds)
    if measure != "outcome":
        return domain.uncertain_replays(lambda states: grounding.uncertainty(states, measure), state.spec, demos)

    def draw(count: int, rng: np.random.Generator):
        """The ``count`` of ``rounds.pool`` times as many uniform draws whose outcome the
        hypotheses split on most evenly (ties in a random order), in the pool's order."""
        pool = domain.draw_replays(demos, count * rounds.pool, rng)
        split = grounding.outcome_disagreement(domain.foresee(demos, pool))
        order = np.lexsort((rng.random(len(split)), -split))
        return take(pool, np.sort(order[:count]))

    return draw


def aim_measure(domain: Domain, rounds: ProbeRounds) -> str:
    """What rounds aimed by uncertainty measure: ``rounds.measure``, ``auto`` resolved to
    the outcome where the domain foresees its replays' states, else disagreement."""
    if rounds.measure != "auto":
        return rounds.measure
    return "outcome" if domain.foresees_replays else "disagreement"


def check_sampling(domain: Domain, config: RunConfig) -> None:
    """Refuses, before any work, probe rounds measured by outcome in a domain that cannot
    foresee a replay's states."""
    rounds = config.probes
    if rounds.rounds and rounds.aim == "uncertainty" and aim_measure(domain, rounds) == "outcome" \
            and not domain.foresees_replays:
        raise InputError(f"the {domain.name} domain cannot foresee a replay's states, which the outcome measure "
                         "needs; use '--uncertainty disagreement' or 'entropy'")


def take(draws: Sequence, index: np.ndarray) -> Sequence:
    """The draws at ``index``: an array's rows, or a list's items."""
    return draws[index] if isinstance(draws, np.ndarray) else [draws[int(i)] for i in index]


def _aiming_config(config: RunConfig) -> TrainConfig:
    """What trains the grounding that aims a round: the run's training, as a committee of
    every hypothesis where the round aims by uncertainty."""
    return replace(config.train, committee=True, restarts=1) if config.probes.aim == "uncertainty" else config.train


def _retrain_rounds(state: RunState) -> None:
    """Each round: GLiDE trained on everything so far (``out/probes/model_R``) aims the
    round's probes, which join the training data."""
    config, probes = state.config, []
    aiming = _aiming_config(config)
    camera = state.domain.camera() if config.probes.aim_on == "observations" else None
    for round_ in range(1, config.probes.rounds + 1):
        grounding = None
        if not (state.out / "probes" / f"round_{round_}{state.domain.record_suffix}").is_file():
            grounding, _ = fit_grounding(state.spec, state.data, aiming, state.out / "probes" / f"model_{round_}",
                                         resume=True, progress=state.tick(f"probes {round_}: GLiDE",
                                                                          aiming.total_epochs),
                                         camera=camera)
        round_data = _probe_round(state, round_, grounding)
        if round_data is not None:
            probes.append(round_data)
            state.data = TrajectorySet.concatenate([state.data, round_data])
    found = TrajectorySet.concatenate(probes) if probes else None
    state.results.update(probes=0 if found is None else len(found),
                         probe_success_fraction=None if found is None else float(found.success.mean()),
                         probe_seconds=sum(state.log.get(f"probes {r}") or 0.0
                                           for r in range(1, config.probes.rounds + 1)))


def _fine_tune_rounds(state: RunState) -> None:
    """Each round: probes of the current model, then fine-tuning on every replay so far;
    each finished round leaves its model and record in ``out/probes/round_R/`` and is taken
    from there on a rerun; the last model replaces ``out/model``, whose ``train.json``
    gains the rounds."""
    config, started = state.config, time.perf_counter()
    grounding, feasibility = state.grounding, state.spec.feasibility_matrix()
    records = []
    for round_ in range(1, config.probes.rounds + 1):
        round_started = time.perf_counter()
        state.data = TrajectorySet.concatenate([state.data, _probe_round(state, round_, grounding)])
        done = state.out / "probes" / f"round_{round_}"
        if (done / "round.json").is_file():
            grounding = replace(grounding, model=load_segmenter(done)[0])
            records.append(read_json(done / "round.json"))
            continue
        tick = state.tick(f"refine {round_}", config.probes.fine_tune.epochs)
        training = training_with_camera(config.train, grounding.spec, grounding.camera)
        model, losses = fine_tune(grounding.model, state.data.select_features(grounding.columns), feasibility,
                                  training, config.probes.fine_tune, progress=tick, workdir=done / "fine_tune",
                                  resume=True, camera=grounding.camera, controls=control_features(state.data, training))
        grounding = replace(grounding, model=model)
        records.append({"replays": len(state.data), "seconds": time.perf_counter() - round_started,
                        "oracle_calls": state.log.get(f"probes {round_}", "oracle_calls"), "final_losses": losses})
        model.save(done)
        write_json_atomic(done / "round.json", records[-1])
        shutil.rmtree(done / "fine_tune")
    grounding.model.save(state.out / "model")
    trained = read_json(state.out / "model" / "train.json")
    write_json_atomic(state.out / "model" / "train.json",
                      {**trained, "refine": {"config": asdict(config.probes.fine_tune), "rounds": records}})
    seconds = time.perf_counter() - started
    state.grounding = grounding
    state.results.update(train_seconds=state.results["train_seconds"] + seconds, refine_seconds=seconds,
                         final_losses=records[-1]["final_losses"])


def _ablations(state: RunState) -> dict[str, Grounding]:
    """GLiDE and each of ``config.ablations``, trained on the same data (resuming); on
    images, the ``states`` ablation too."""
    config, methods, camera = state.config, {"GLiDE": state.grounding}, state.domain.camera()
    names = [*config.ablations, *(["states"] if camera is not None and "states" not in config.ablations else [])]
    for name in names:
        methods[name], summary = fit_grounding(state.spec, state.data, config.train, state.out / "ablations" / name,
                                               ablation=name, resume=True,
                                               progress=state.tick(name, training_epochs(config.train, state.spec,
                                                                                         camera, name)),
                                               camera=camera)
        state.results.setdefault("ablations", {})[name] = {"train_seconds": summary["train_seconds"]}
    return methods


def _evaluate(state: RunState, methods: dict[str, Grounding]) -> None:
    """Each method's label accuracy on the held-out replays, and where the domain has
    ground truth its mode accuracy on the demonstrations and the domain's own metrics;
    the segmentation bars and the domain's figures."""
    domain, truth = state.domain, state.domain.ground_truth()
    demo_set = domain.trajectories(state.demos)
    true_modes = truth.modes(state.demos) if truth is not None else None
    segmentations, metrics = {}, {}
    heldout = _heldout_demonstrations(state) if truth is not None and state.config.heldout_demos else None
    for name, grounding in methods.items():
        segmentations[name] = grounding.predict(demo_set.states)
        found = {}
        if state.test is not None:
            found["label_accuracy"] = label_accuracy(grounding.predict(state.test.states), state.test.success,
                                                     grounding.spec.feasibility_matrix(), state.test.lengths)
        if truth is not None:
            found["mode_accuracy"] = mode_accuracy(segmentations[name], true_modes, demo_set.lengths)
            if heldout is not None:
                held_set, held_modes = heldout
                found["heldout_mode_accuracy"] = mode_accuracy(grounding.predict(held_set.states), held_modes,
                                                               held_set.lengths)
            found.update(truth.metrics(grounding.predict))
        metrics[name] = found
        (state.results if name == "GLiDE" else state.results["ablations"][name]).update(found)
    _save_segmentation(state, demo_set, segmentations["GLiDE"])
    demo_entropy, maps = _uncertainty(state, demo_set, truth)
    plots.plot_method_segmentations(true_modes, segmentations, demo_set.lengths, state.spec.num_modes,
                                    state.out / "segmentation.png", [m.name for m in state.spec.modes],
                                    min(len(demo_set), 6), entropy=demo_entropy)
    if truth is not None:
        truth.plots(state.out, state.demos, {name: g.predict for name, g in methods.items()}, metrics, state.data,
                    maps)


def _save_segmentation(state: RunState, demo_set: TrajectorySet, modes: np.ndarray) -> None:
    """``segmented_demos.npz``: the demonstrations with GLiDE's mode of every step, what
    ``modeground export`` reads. A domain that names no features (or names other columns
    than its trajectories hold) has each column exported as a feature of its own."""
    domain = state.domain
    features = tuple((f.name, f.width) for f in domain.features)
    if column_names(domain.features) != demo_set.feature_names:
        features = tuple((name, 1) for name in demo_set.feature_names)
    try:
        segmented = SegmentedDemos(demo_set.states, demo_set.lengths, np.where(demo_set.mask, modes, -1),
                                   domain.actions(state.demos), demo_set.feature_names, features, domain.action_names,
                                   tuple(m.name for m in state.spec.modes), domain.control_hz, domain.description)
    except ValueError as err:
        raise InputError(f"the {domain.name} domain's actions() do not fit its demonstrations: {err}") from None
    segmented.save(state.out / SEGMENTED_FILE)


def _uncertainty(state: RunState, demo_set: TrajectorySet, truth) -> tuple[np.ndarray | None, dict]:
    """GLiDE's predictive entropy (nats) of every demonstration step, ``(N, T)`` (NaN past
    each end), and of the domain's evaluation states (:meth:`GroundTruth.uncertainty_maps`),
    saved in ``uncertainty.npz``; their means and maxima go to the results. Nothing for a
    grounding without beliefs."""
    grounding = state.grounding
    if not isinstance(grounding.model, Classifier):
        return None, {}
    demo_entropy = np.where(demo_set.mask, grounding.uncertainty(demo_set.states, "entropy"), np.nan)
    maps = truth.uncertainty_maps(lambda states: grounding.uncertainty(states, "entropy")) if truth else {}
    arrays = {"demo_entropy": demo_entropy.astype(np.float32), **{k: v.astype(np.float32) for k, v in maps.items()}}
    with atomic_path(state.out / "uncertainty.npz") as tmp:
        np.savez_compressed(tmp, **arrays)
    state.results["uncertainty"] = {f"{name}_{stat}": float(fn(values)) for name, values in arrays.items()
                                    for stat, fn in (("mean", np.nanmean), ("max", np.nanmax))}
    return demo_entropy, maps
