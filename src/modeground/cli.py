"""The ``modeground`` command line."""

from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from modeground.config import RunConfig
from modeground.domains.nav.domain import NavDomain, NavSettings
from modeground.domains.robosuite.domain import RobosuiteDomain
from modeground.errors import InputError, LLMError

# the defaults the options show, from the config dataclasses (the one place they are written)
LOOP_RUN, NAV_RUN, NAV_SETTINGS = RunConfig(), NavDomain.run_config(), NavSettings()
ROBOSUITE_RUN = RobosuiteDomain.run_config("lift")

app = typer.Typer(help="GLiDE: ground language plans in demonstrations through counterfactual perturbations.",
                  no_args_is_help=True, add_completion=False)
nav_app = typer.Typer(help="The 2D polygon navigation domain.", no_args_is_help=True)
run_app = typer.Typer(help="Whole pipelines, end to end, into a run directory.", no_args_is_help=True)
app.add_typer(nav_app, name="nav")
app.add_typer(run_app, name="run")
console = Console(stderr=True)


@contextmanager
def _user_errors():
    try:
        yield
    except InputError as err:
        console.print(f"[red]error:[/red] {err}", highlight=False, soft_wrap=True)
        raise typer.Exit(2)
    except LLMError as err:
        console.print(f"[red]error:[/red] {err}", highlight=False, soft_wrap=True)
        raise typer.Exit(1)


@contextmanager
def _progress(description: str, total: int):
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TextColumn("{task.fields[note]}"))
    with Progress(*columns, console=console, transient=False, disable=not console.is_terminal) as bar:
        tasks: dict[str, int] = {}

        def update(name: str, done: int, total_: int = total, note: str = "") -> None:
            if name not in tasks:
                tasks[name] = bar.add_task(f"{description} {name}".strip(), total=total_, note="")
            bar.update(tasks[name], completed=done, note=note)

        yield update


def _load_task(path: Path):
    from modeground.domains.nav.task import PolygonTask

    return PolygonTask.load(path)


@nav_app.command("new")
def nav_new(modes: int = typer.Option(5, min=2, help="number of modes K (free space + K-1 polygons)"),
            seed: int = typer.Option(0, help="random seed"),
            out: Path = typer.Option(..., help="task file to write (JSON)")) -> None:
    """Generate a random chain of connected convex polygons."""
    from modeground.domains.nav.generator import generate_task

    with _user_errors():
        generate_task(modes, seed).save(out)
    console.print(f"wrote {out} ({modes} modes, seed {seed})")


@nav_app.command("demos")
def nav_demos(task: Path = typer.Option(..., help="task file"), n: int = typer.Option(6, min=1, help="number of demos"),
              seed: int = typer.Option(0), length: int = typer.Option(100, min=2, help="states per demo (T)"),
              out: Path = typer.Option(..., help="trajectory file to write (.npz)")) -> None:
    """Scripted successful demonstrations."""
    from modeground.domains.nav.demos import scripted_demos

    with _user_errors():
        demos = scripted_demos(_load_task(task), n, seed=seed, length=length)
        demos.save(out)
    console.print(f"wrote {out}: {n} demonstrations of {length} states")


@app.command()
def augment(task: Path = typer.Option(..., help="task file"), demos: Path = typer.Option(..., help="demonstrations (.npz)"),
            n_success: int = typer.Option(500, min=1), n_fail: int = typer.Option(500, min=1), seed: int = typer.Option(0),
            perturbation: str = typer.Option("detour", help="detour | impulse | mixed"),
            out: Path = typer.Option(..., help="trajectory file to write (.npz)")) -> None:
    """Perturbed demo replays labelled by the task's success oracle."""
    from modeground.data import TrajectorySet
    from modeground.domains.nav.domain import augment as run_augment

    with _user_errors():
        nav = _load_task(task)
        demo_set = TrajectorySet.load(demos)
        data, report = run_augment(nav, demo_set, n_success, n_fail, seed, perturbation)
        data.save(out)
    print(json.dumps({"out": str(out), "n_success": n_success, "n_fail": n_fail,
                      "raw_success_fraction": round(report.raw_success_fraction, 4), "generated": report.generated}))


_RESTARTS_HELP = "independent races (seeds seed, seed+1, ...) trained to the end; the lowest final training loss is kept (default 1; run robosuite: 2)"
_FAILURE_LOSS_HELP = ("L_fail: 'paper' (clipped at -1, weight 1) or 'log' (max(0, -log E), weight 0.5; "
                      "history/nav-measurements.md)")


def _train_config(seed: int, epochs: Optional[int], hypotheses: Optional[int], base=None,
                  failure_loss: Optional[str] = None, restarts: Optional[int] = None):
    """``base`` (default: ``TrainConfig()``, what ``modeground train`` uses) with the command's overrides."""
    from dataclasses import replace

    from modeground.grounding.train import FAILURE_LOSSES, TrainConfig, with_failure_loss

    config = replace(base or TrainConfig(), seed=seed)
    if failure_loss is not None:
        if failure_loss not in FAILURE_LOSSES:
            raise InputError(f"option '--failure-loss' is {failure_loss!r}; expected one of {', '.join(FAILURE_LOSSES)}")
        config = with_failure_loss(config, failure_loss)
    if epochs is not None:
        config = replace(config, epochs=epochs, race_epochs=min(config.race_epochs, epochs))
    if hypotheses is not None:
        config = replace(config, hypotheses=hypotheses)
    if restarts is not None:
        config = replace(config, restarts=restarts)
    return config


@app.command()
def train(task: Optional[Path] = typer.Option(None, help="nav task file; the spec follows from it"),
          data: Path = typer.Option(..., help="labelled trajectories (.npz)"),
          spec: Optional[Path] = typer.Option(None, help="task spec file; overrides the one implied by --task"),
          ablation: Optional[str] = typer.Option(None, help="no_counterfactual | wrong_feasibility | no_prediction_losses | kmeans"),
          seed: int = typer.Option(0),
          epochs: Optional[int] = typer.Option(None, min=1, help=f"training epochs (default {LOOP_RUN.train.epochs})"),
          hypotheses: Optional[int] = typer.Option(None, min=1, help="hypotheses raced at the start "
                                                   f"(default {LOOP_RUN.train.hypotheses})"),
          restarts: Optional[int] = typer.Option(None, min=1, help=_RESTARTS_HELP),
          failure_loss: str = typer.Option("paper", help=_FAILURE_LOSS_HELP),
          resume: bool = typer.Option(False, help="continue an interrupted run in --out"),
          out: Path = typer.Option(..., help="model directory to write")) -> None:
    """Train the grounding classifier."""
    from modeground.data import TrajectorySet
    from modeground.grounding.ablations import check_ablation
    from modeground.grounding.fit import fit_grounding
    from modeground.spec import TaskSpec

    with _user_errors():
        check_ablation(ablation)
        if spec is not None:
            task_spec = TaskSpec.load(spec)
        elif task is not None:
            task_spec = _load_task(task).spec()
        else:
            raise InputError("give '--task' (a nav task file) or '--spec' (a task spec file)")
        trajectories = TrajectorySet.load(data, require_both_labels=ablation != "no_counterfactual")
        if spec is None:
            _check_nav_states(trajectories, data)
        config = _train_config(seed, epochs, hypotheses, failure_loss=failure_loss, restarts=restarts)
        with _progress("training", config.total_epochs) as update:
            _, summary = fit_grounding(task_spec, trajectories, config, out, ablation=ablation, resume=resume,
                                       progress=lambda e, s: update("", e))
    print(json.dumps({"out": str(out), "train_seconds": round(summary["train_seconds"], 2),
                      "final_losses": summary.get("final_losses")}))


@app.command()
def evaluate(task: Path = typer.Option(..., help="nav task file (ground truth)"),
             model: Path = typer.Option(..., help="model directory"),
             data: Optional[Path] = typer.Option(None, help="held-out labelled trajectories for label accuracy")) -> None:
    """Mode overlap, mIoU and label accuracy as JSON."""
    from modeground.data import TrajectorySet
    from modeground.domains.nav.domain import NavGroundTruth
    from modeground.metrics import label_accuracy

    with _user_errors():
        nav = _load_task(task)
        segmenter, spec = _load_nav_model(model)
        result = NavGroundTruth(nav).metrics(segmenter.predict)
        if data:
            trajectories = _check_nav_states(TrajectorySet.load(data), data)
            result["label_accuracy"] = label_accuracy(segmenter.predict(trajectories.states), trajectories.success,
                                                      (spec or nav.spec()).feasibility_matrix(), trajectories.lengths)
    print(json.dumps({k: round(v, 4) for k, v in result.items()}))


def _check_nav_states(trajectories, path: Path):
    """``trajectories``, if their states are the 2D task's (x, y) positions."""
    if trajectories.states.shape[2] != 2:
        raise InputError(f"field 'states' has shape {trajectories.states.shape}; a 2D task's states are (N, T, 2) "
                         "positions (x, y)", str(path))
    return trajectories


def _load_nav_model(directory: Path):
    """A saved segmenter and its spec, if it reads the 2D task's two columns."""
    from modeground.grounding.fit import input_width, load_segmenter

    segmenter, spec = load_segmenter(directory)
    if input_width(segmenter) != 2:
        raise InputError(f"the model reads states of {input_width(segmenter)} columns; a 2D task's states have 2 "
                         "(x, y): it was trained on other data", str(directory))
    return segmenter, spec


_BACKEND_HELP = "recorded | openai (any OpenAI-compatible endpoint) | anthropic"
_MODEL_HELP = "model name (default: gpt-4o for openai, claude-sonnet-4-5 for anthropic)"
_BASE_URL_HELP = "endpoint URL, e.g. http://localhost:11434/v1 (Ollama) or http://localhost:8000/v1 (vLLM)"


@app.command()
def plan(task: str = typer.Argument(..., help="the task in words, e.g. 'move the can from tray 1 to tray 2'"),
         features: Optional[str] = typer.Option(None, help="available features, comma separated "
                                                          "(default: the recorded task's list)"),
         backend: str = typer.Option("recorded", help=_BACKEND_HELP),
         model: Optional[str] = typer.Option(None, help=_MODEL_HELP),
         base_url: Optional[str] = typer.Option(None, help=_BASE_URL_HELP),
         repairs: int = typer.Option(2, min=0, help="times a reply that does not parse is sent back with the error"),
         timeout: float = typer.Option(60.0, help="seconds per request"),
         retries: int = typer.Option(3, min=0, help="HTTP retries on 429, 5xx and timeouts"),
         cache_dir: Optional[Path] = typer.Option(None, help="reply cache (default ~/.cache/modeground/llm)"),
         recorded_dir: Optional[Path] = typer.Option(None, help="your own directory of recorded replies"),
         out: Path = typer.Option(..., help="task spec file to write (JSON)")) -> None:
    """Ask an LLM for the task's modes, feasible transitions, features and goals."""
    from modeground.llm.planner import LLMConfig, plan_task
    from modeground.llm.recordings import find_recording

    with _user_errors():
        config = LLMConfig(backend, model, base_url, repairs, timeout, retries,
                               str(recorded_dir) if recorded_dir else None, str(cache_dir) if cache_dir else None)
        backend_ = config.make_backend()
        names = features.split(",") if features is not None else list(find_recording(task, recorded_dir).features)
        result = plan_task(task, names, backend_, config.make_cache(), repairs)
        result.spec.save(out)
    _print_plan(result, backend_)
    console.print(f"wrote {out}")


def _print_plan(result, backend) -> None:
    from rich.table import Table

    spec, stdout = result.spec, Console()
    stdout.print(f"plan for {spec.task!r}\nfrom: {backend.name} ({backend.model}), {result.source}", highlight=False)
    steps = Table("mode", "name", "description", "goal")
    for k, mode in enumerate(spec.modes):
        steps.add_row(str(k), mode.name, mode.description, spec.goals[k] if spec.goals else "-")
    matrix = Table("from \\ to", *(str(k) for k in range(spec.num_modes)))
    for k, row in enumerate(spec.feasibility_matrix().astype(int)):
        matrix.add_row(str(k), *map(str, row))
    stdout.print(steps, highlight=False)
    stdout.print("feasibility matrix (0: feasible; -n: skips n modes)", matrix, highlight=False)
    stdout.print(f"selected features: {', '.join(spec.features)}", highlight=False)
    stdout.print(f"reversals allowed: {'yes' if spec.allow_reversal else 'no'}", highlight=False)
    for note in result.notes:
        stdout.print(f"note: {note}", highlight=False)


_ABLATIONS_HELP = "methods trained beside GLiDE: all, none, or names comma separated"


def _ablations(value: Optional[str], domain) -> tuple[str, ...]:
    """``--ablations``: None keeps ``default``; 'all' is the domain's list."""
    from modeground.grounding.ablations import check_ablation

    if value in ("all", "none"):
        return tuple(domain.ablations) if value == "all" else ()
    names = tuple(n.strip() for n in value.split(",") if n.strip())
    for name in names:
        try:
            check_ablation(name)
        except InputError:
            raise InputError(f"option '--ablations' names {name!r}; expected all, none, or names among "
                             f"{', '.join(domain.ablations)}") from None
    return names


def _finish_run_config(config, domain, seed: int, *, ablations: Optional[str], epochs, hypotheses, restarts,
                       failure_loss=None, backend: str, model, base_url, demos_file, spec, workers=None, demos=None):
    """The domain's defaults (``config``) with the options a user gave."""
    from dataclasses import replace

    from modeground.llm.planner import LLMConfig

    changes = {"train": _train_config(seed, epochs, hypotheses, config.train, failure_loss, restarts),
               "llm": LLMConfig(backend=backend, model=model, base_url=base_url),
               "demos_file": str(demos_file) if demos_file else None, "spec_file": str(spec) if spec else None}
    if ablations is not None:
        changes["ablations"] = _ablations(ablations, domain)
    if workers is not None:
        changes["workers"] = workers
    if demos is not None:
        changes["demos"] = demos
    return replace(config, **changes)


def _run_with_progress(domain, config, out: Path) -> dict:
    from modeground.run import run

    with _progress("", config.train.total_epochs) as update:
        return run(domain, config, out, progress=update)


def _print_run(results: dict, out: Path, keys: tuple[str, ...], ablation_key: str, suffix: str) -> None:
    summary = {k: results[k] for k in keys if results.get(k) is not None}
    summary.update({f"{k}{suffix}": v[ablation_key] for k, v in results.get("ablations", {}).items()})
    for name, block in results.get("policies", {}).items():
        summary.update({f"{name}_success": block["success"], f"{name}_success_perturbed": block["success_perturbed"]})
    print(json.dumps({k: round(v, 4) for k, v in summary.items()} | {"out": str(out)}))


_DEMOS_FILE_HELP = "demonstrations from a file instead of scripted ones"
_SPEC_HELP = "a task spec file to use instead of asking the LLM"


@run_app.command("nav")
def run_nav(task: Optional[Path] = typer.Option(None, help="nav task file"),
            modes: Optional[int] = typer.Option(None, min=2, help="generate a task with this many modes instead"),
            seed: int = typer.Option(0),
            ablations: Optional[str] = typer.Option(None, help=_ABLATIONS_HELP + " (default none; all: the paper's "
                                                    "ablations and the k-means baseline)"),
            policies: bool = typer.Option(False, help="also evaluate BC, GLiDE+BC and GLiDE+Planning (Table 1)"),
            episodes: Optional[int] = typer.Option(None, min=1, help="episodes per policy, setting and training seed "
                                                   f"(default {NAV_SETTINGS.policy.episodes})"),
            policy_seeds: Optional[int] = typer.Option(None, min=1, help="training seeds of the policies "
                                                       f"(default {NAV_SETTINGS.policy.seeds})"),
            demos: Optional[int] = typer.Option(None, min=1, help="scripted demonstrations "
                                                f"(default {NAV_RUN.demos})"),
            demos_file: Optional[Path] = typer.Option(None, help=_DEMOS_FILE_HELP + " (a trajectory .npz)"),
            workers: Optional[int] = typer.Option(None, min=1, help="replay processes (the same replays whatever "
                                                  f"the count; default {NAV_RUN.workers})"),
            n_success: Optional[int] = typer.Option(None, min=1, help="successful training replays "
                                                    f"(default {NAV_RUN.replays.successes})"),
            n_fail: Optional[int] = typer.Option(None, min=1, help="failing training replays "
                                                 f"(default {NAV_RUN.replays.failures})"),
            epochs: Optional[int] = typer.Option(None, min=1), hypotheses: Optional[int] = typer.Option(None, min=1),
            restarts: Optional[int] = typer.Option(None, min=1, help=_RESTARTS_HELP),
            failure_loss: str = typer.Option("log", help=_FAILURE_LOSS_HELP),
            refine_rounds: Optional[int] = typer.Option(None, min=0, help="rounds of probes of the learned boundaries, "
                                                        "each followed by fine-tuning (beyond the paper; 0: the "
                                                        f"paper's single round; default "
                                                        f"{NAV_RUN.probes.rounds})"),
            spec: Optional[Path] = typer.Option(None, help=_SPEC_HELP),
            backend: str = typer.Option("recorded", help="who writes the plan: " + _BACKEND_HELP),
            model: Optional[str] = typer.Option(None, help=_MODEL_HELP),
            base_url: Optional[str] = typer.Option(None, help=_BASE_URL_HELP),
            out: Path = typer.Option(..., help="run directory (a rerun with the same settings continues it)")) -> None:
    """The whole 2D loop: task, demos, perturbations, training, evaluation, plots."""
    from dataclasses import replace

    from modeground.config import ReplayBudget
    from modeground.domains.nav.generator import generate_task

    with _user_errors():
        if (task is None) == (modes is None):
            raise InputError("give exactly one of '--task' and '--modes'")
        nav = _load_task(task) if task else generate_task(modes, seed)
        defaults, settings = NavDomain.run_config(seed), NavSettings()
        policy = replace(settings.policy, episodes=episodes or settings.policy.episodes,
                         seeds=policy_seeds or settings.policy.seeds)
        domain = NavDomain(nav, replace(settings, policies=policies, policy=policy))
        budget = ReplayBudget(successes=n_success or defaults.replays.successes,
                              failures=n_fail or defaults.replays.failures)
        rounds = defaults.probes.rounds if refine_rounds is None else refine_rounds
        config = replace(defaults, replays=budget, probes=replace(defaults.probes, rounds=rounds, budget=budget))
        config = _finish_run_config(config, domain, seed, ablations=ablations, epochs=epochs, hypotheses=hypotheses,
                                    restarts=restarts, failure_loss=failure_loss, backend=backend, model=model,
                                    base_url=base_url, demos_file=demos_file, spec=spec, demos=demos,
                                    workers=workers)
        results = _run_with_progress(domain, config, out)
    _print_run(results, out, ("mode_overlap", "mode_miou", "label_accuracy", "train_seconds"), "mode_overlap",
               "_overlap")


@run_app.command("robosuite")
def run_robosuite(task: str = typer.Option(..., help="lift, can or square"), seed: int = typer.Option(0),
                  demos: Optional[int] = typer.Option(None, min=1, help="scripted demonstrations (default "
                                                      f"{ROBOSUITE_RUN.demos})"),
                  demos_file: Optional[Path] = typer.Option(None, help=_DEMOS_FILE_HELP + " (robomimic low-dim "
                                                            "HDF5; robomimic's own files are read too)"),
                  replays: Optional[int] = typer.Option(None, min=1, help="perturbed replays, labelled by the "
                                                        f"simulator (default {ROBOSUITE_RUN.replays.count})"),
                  workers: Optional[int] = typer.Option(None, min=1, help="simulator processes for the replays "
                                                        f"(default {ROBOSUITE_RUN.workers})"),
                  push_releases: Optional[int] = typer.Option(None, min=0, help="push+release replays per "
                                                              "demonstration, begun in the last 30 steps of its "
                                                              "hold (default: the task's, 8 for square, else 0)"),
                  probe_rounds: int = typer.Option(0, min=0, help="rounds of release probes at a trained "
                                                   "classifier's mode boundaries before the final training"),
                  ablations: Optional[str] = typer.Option(None, help=_ABLATIONS_HELP + " (default all)"),
                  epochs: Optional[int] = typer.Option(None, min=1), hypotheses: Optional[int] = typer.Option(None, min=1),
                  restarts: Optional[int] = typer.Option(None, min=1, help=_RESTARTS_HELP),
                  spec: Optional[Path] = typer.Option(None, help=_SPEC_HELP),
                  backend: str = typer.Option("recorded", help="who writes the plan: " + _BACKEND_HELP),
                  model: Optional[str] = typer.Option(None, help=_MODEL_HELP),
                  base_url: Optional[str] = typer.Option(None, help=_BASE_URL_HELP),
                  out: Path = typer.Option(..., help="run directory (a rerun with the same settings continues it)")) -> None:
    """Manipulation grounding (Table 2): demos, replays in MuJoCo, training with the dynamics loss,
    ablations, mode accuracy against the appendix rules, plots. Needs the [robosuite] extra."""
    from dataclasses import replace

    from modeground.domains.robosuite.domain import RobosuiteSettings

    with _user_errors():
        domain = RobosuiteDomain(RobosuiteSettings.for_task(task, push_releases))
        config = RobosuiteDomain.run_config(task, seed, push_releases)
        config = replace(config, replays=replace(config.replays, count=replays or config.replays.count),
                         probes=replace(config.probes, rounds=probe_rounds))
        config = _finish_run_config(config, domain, seed, ablations=ablations, epochs=epochs, hypotheses=hypotheses,
                                    restarts=restarts, backend=backend, model=model, base_url=base_url,
                                    demos_file=demos_file, spec=spec, workers=workers, demos=demos)
        results = _run_with_progress(domain, config, out)
    _print_run(results, out, ("mode_accuracy", "replay_success_fraction"), "mode_accuracy", "_accuracy")


@run_app.command("domain")
def run_domain(name: str = typer.Argument(..., help="a registered domain, or an import path package.module:Domain "
                                          "(a Domain subclass, or a function returning a domain)"),
               seed: int = typer.Option(0),
               demos: Optional[int] = typer.Option(None, min=1, help=f"demonstrations (default {LOOP_RUN.demos})"),
               demos_file: Optional[Path] = typer.Option(None, help=_DEMOS_FILE_HELP),
               replays: Optional[int] = typer.Option(None, min=1, help="perturbed replays "
                                                     f"(default {LOOP_RUN.replays.count})"),
               workers: Optional[int] = typer.Option(None, min=1, help="replay processes "
                                                     f"(default {LOOP_RUN.workers})"),
               ablations: Optional[str] = typer.Option(None, help=_ABLATIONS_HELP + " (default none)"),
               epochs: Optional[int] = typer.Option(None, min=1), hypotheses: Optional[int] = typer.Option(None, min=1),
               restarts: Optional[int] = typer.Option(None, min=1, help=_RESTARTS_HELP),
               spec: Optional[Path] = typer.Option(None, help=_SPEC_HELP),
               backend: str = typer.Option("recorded", help="who writes the plan: " + _BACKEND_HELP),
               model: Optional[str] = typer.Option(None, help=_MODEL_HELP),
               base_url: Optional[str] = typer.Option(None, help=_BASE_URL_HELP),
               out: Path = typer.Option(..., help="run directory (a rerun with the same settings continues it)")) -> None:
    """Any domain through the one run loop, with the loop's defaults and the domain's training settings."""
    from dataclasses import replace

    from modeground import domains

    with _user_errors():
        try:
            domain = domains.get(name)()
        except TypeError as err:
            raise InputError(f"the domain {name!r} cannot be made without arguments ({err}); it may have a "
                             "command of its own (modeground run --help)") from None
        config = RunConfig(seed=seed, train=replace(domain.train_config(), seed=seed))
        config = replace(config, replays=replace(config.replays, count=replays or config.replays.count))
        config = _finish_run_config(config, domain, seed, ablations=ablations, epochs=epochs, hypotheses=hypotheses,
                                    restarts=restarts, backend=backend, model=model, base_url=base_url,
                                    demos_file=demos_file, spec=spec, workers=workers, demos=demos)
        results = _run_with_progress(domain, config, out)
    _print_run(results, out, ("mode_accuracy", "label_accuracy"), "mode_accuracy", "_accuracy")


@app.command()
def rollout(task: Path = typer.Option(..., help="nav task file"),
            model: Path = typer.Option(..., help="model directory (the grounding classifier)"),
            policy: str = typer.Option("glide_planning", help="bc | glide_bc | glide_planning"),
            episodes: int = typer.Option(100, min=1), perturb: bool = typer.Option(False, help="external perturbations"),
            seed: int = typer.Option(0), seeds: int = typer.Option(1, min=1, help="training seeds of the policy"),
            demos: Optional[Path] = typer.Option(None, help="demonstrations (default: demos.npz beside MODEL)"),
            max_steps: int = typer.Option(NAV_SETTINGS.policy.max_steps, min=1,
                                          help="steps before an episode times out"),
            video: Optional[Path] = typer.Option(None, help="save episode --video-episode as .gif or .mp4"),
            video_episode: int = typer.Option(0, help="which episode the video and --plot show"),
            plot: Optional[Path] = typer.Option(None, help="save that episode as a figure (.png, .pdf)"),
            out: Optional[Path] = typer.Option(None, help="write the results as JSON here too")) -> None:
    """Run a policy for N episodes and report its success rate and its failures."""
    from modeground.data import TrajectorySet
    from modeground.domains.nav.policies import METHODS, PolicyEvalConfig, make_policy, run_episodes, summarise
    with _user_errors():
        if policy not in METHODS:
            raise InputError(f"option '--policy' is {policy!r}; expected one of {', '.join(METHODS)}")
        if not 0 <= video_episode < episodes:
            raise InputError(f"option '--video-episode' is {video_episode}; expected 0..{episodes - 1} (one of the episodes)")
        if video is not None and video.suffix not in (".gif", ".mp4"):
            raise InputError(f"option '--video' is {str(video)!r}; expected a .gif or .mp4 file")
        nav = _load_task(task)
        classifier, spec = _load_nav_model(model)
        spec = spec or nav.spec()
        demo_path = demos or model.parent / "demos.npz"
        if not demo_path.is_file():
            raise InputError("no demonstrations here; give '--demos' (a trajectory file)", str(demo_path))
        demo_states = TrajectorySet.load(demo_path).states
        config = PolicyEvalConfig(episodes=episodes, seeds=seeds, max_steps=max_steps)
        trained = make_policy(policy, classifier, spec, demo_states, nav, [seed * 1000 + s for s in range(seeds)],
                              config)
        result = run_episodes(nav, trained, classifier, config, seed, seeds, perturb, record=episodes)
        summary = summarise(result, seeds, [m.name for m in spec.modes], spec.feasibility_matrix(), 10)
        _save_episode_media(nav, classifier, spec, result, video_episode, video, plot, policy)
        report = {"policy": policy, "episodes": episodes, "seeds": seeds, "perturb": perturb, "seed": seed, **summary}
        if out is not None:
            from modeground.io import write_json_atomic

            write_json_atomic(out, report)
    print(json.dumps({k: report[k] for k in ("policy", "episodes", "seeds", "perturb", "success", "stderr")}
                     | {"failures": [f["text"] for f in report["failures"][:3]]}))


def _save_episode_media(nav, classifier, spec, result, episode: int, video, plot, policy: str) -> None:
    from modeground.domains.nav import plots
    from modeground.domains.nav.policies import plot_rollout_episode

    _, _, grid = nav.grid()
    predicted_map = classifier.predict(grid)
    if plot is not None:
        plot_rollout_episode(nav, classifier, spec, result, episode, plot, predicted_map, policy)
    if video is not None:
        states = result.trajectories[episode, : result.lengths[episode]]
        plots.save_episode_animation(nav, states, classifier.predict(states), video, predicted_map)


if __name__ == "__main__":
    app()
