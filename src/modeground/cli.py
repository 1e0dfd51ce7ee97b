"""The ``modeground`` command line."""

from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from modeground.errors import InputError, LLMError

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
    from modeground.domains.nav.perturb import KINDS
    from modeground.domains.nav.perturb import augment as run_augment

    with _user_errors():
        if perturbation not in KINDS:
            raise InputError(f"option '--perturbation' is {perturbation!r}; expected one of {', '.join(KINDS)}")
        nav = _load_task(task)
        demo_set = TrajectorySet.load(demos)
        data, report = run_augment(demo_set, nav.success, nav.bounds, n_success, n_fail, seed, perturbation)
        data.save(out)
    print(json.dumps({"out": str(out), "n_success": n_success, "n_fail": n_fail,
                      "raw_success_fraction": round(report.raw_success_fraction, 4), "generated": report.generated}))


_RESTARTS_HELP = "independent races (seeds seed, seed+1, ...) trained to the end; the lowest final training loss is kept (default 1; run robosuite: 2)"
_FAILURE_LOSS_HELP = ("L_fail: 'paper' (clipped at -1, weight 1) or 'log' (max(0, -log E), weight 0.5; "
                      "docs/nav-measurements.md)")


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
          seed: int = typer.Option(0), epochs: Optional[int] = typer.Option(None, min=1, help="training epochs (default 300)"),
          hypotheses: Optional[int] = typer.Option(None, min=1, help="hypotheses raced at the start (default 8)"),
          restarts: Optional[int] = typer.Option(None, min=1, help=_RESTARTS_HELP),
          failure_loss: str = typer.Option("paper", help=_FAILURE_LOSS_HELP),
          resume: bool = typer.Option(False, help="continue an interrupted run in --out"),
          out: Path = typer.Option(..., help="model directory to write")) -> None:
    """Train the grounding classifier."""
    from modeground.data import TrajectorySet
    from modeground.grounding.ablations import check_ablation
    from modeground.pipeline import fit_grounding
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
    from modeground.pipeline import evaluate_grounding, load_segmenter

    with _user_errors():
        nav = _load_task(task)
        segmenter, spec = load_segmenter(model)
        trajectories = TrajectorySet.load(data) if data else None
        result = evaluate_grounding(nav, segmenter, spec or nav.spec(), trajectories)
    print(json.dumps({k: round(v, 4) for k, v in result.items()}))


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


@run_app.command("nav")
def run_nav(task: Optional[Path] = typer.Option(None, help="nav task file"),
            modes: Optional[int] = typer.Option(None, min=2, help="generate a task with this many modes instead"),
            seed: int = typer.Option(0), ablations: bool = typer.Option(False, help="also run ablations and baselines"),
            policies: bool = typer.Option(False, help="also evaluate BC, GLiDE+BC and GLiDE+Planning (Table 1)"),
            episodes: int = typer.Option(1000, min=1, help="episodes per policy, setting and training seed"),
            policy_seeds: int = typer.Option(10, min=1, help="training seeds of the policies"),
            n_success: int = typer.Option(2000, min=1, help="successful training replays"),
            n_fail: int = typer.Option(2000, min=1, help="failing training replays"),
            epochs: Optional[int] = typer.Option(None, min=1), hypotheses: Optional[int] = typer.Option(None, min=1),
            restarts: Optional[int] = typer.Option(None, min=1, help=_RESTARTS_HELP),
            failure_loss: str = typer.Option("log", help=_FAILURE_LOSS_HELP),
            refine_rounds: int = typer.Option(2, min=0, help="rounds of probes of the learned boundaries, "
                                                             "each followed by fine-tuning (beyond the paper; "
                                                             "0: the paper's single round)"),
            backend: str = typer.Option("recorded", help="who writes the plan: " + _BACKEND_HELP),
            model: Optional[str] = typer.Option(None, help=_MODEL_HELP),
            base_url: Optional[str] = typer.Option(None, help=_BASE_URL_HELP),
            resume: bool = typer.Option(False, help="continue an interrupted run in --out"),
            out: Path = typer.Option(..., help="run directory")) -> None:
    """The whole 2D loop: task, demos, perturbations, training, evaluation, plots."""
    from modeground.domains.nav.generator import generate_task
    from modeground.grounding.refine import RefineConfig
    from modeground.llm.planner import LLMConfig
    from modeground.pipeline import NavRunConfig, nav_train_config
    from modeground.domains.nav.policies import PolicyEvalConfig
    from modeground.pipeline import run_nav as run

    with _user_errors():
        if (task is None) == (modes is None):
            raise InputError("give exactly one of '--task' and '--modes'")
        nav = _load_task(task) if task else generate_task(modes, seed)
        config = NavRunConfig(modes=nav.num_modes, seed=seed, ablations=ablations, n_success=n_success, n_fail=n_fail,
                              train=_train_config(seed, epochs, hypotheses, nav_train_config(), failure_loss, restarts),
                              llm=LLMConfig(backend=backend, model=model, base_url=base_url),
                              policies=policies, policy=PolicyEvalConfig(episodes=episodes, seeds=policy_seeds),
                              refine=RefineConfig(rounds=refine_rounds))
        with _progress("", config.train.total_epochs) as update:
            results = run(nav, config, out, resume=resume, progress=update)
    summary = {k: results[k] for k in ("mode_overlap", "mode_miou", "label_accuracy", "train_seconds")}
    summary.update({f"{k}_overlap": v["mode_overlap"] for k, v in results.get("ablations", {}).items()})
    for name, block in results.get("policies", {}).items():
        summary.update({f"{name}_success": block["success"], f"{name}_success_perturbed": block["success_perturbed"]})
    print(json.dumps({k: round(v, 4) for k, v in summary.items()} | {"out": str(out)}))


@run_app.command("robosuite")
def run_robosuite(task: str = typer.Option(..., help="lift, can or square"), seed: int = typer.Option(0),
                  demos: int = typer.Option(10, min=1, help="scripted demonstrations"),
                  replays: int = typer.Option(200, min=1, help="perturbed replays, labelled by the simulator"),
                  workers: int = typer.Option(2, min=1, help="simulator processes for the replays"),
                  push_releases: Optional[int] = typer.Option(None, min=0, help="push+release replays per "
                                                              "demonstration, begun in the last 30 steps of its "
                                                              "hold (default: the task's, 8 for square, else 0)"),
                  probe_rounds: int = typer.Option(0, min=0, help="rounds of release probes at a trained "
                                                   "classifier's mode boundaries before the final training"),
                  epochs: Optional[int] = typer.Option(None, min=1), hypotheses: Optional[int] = typer.Option(None, min=1),
                  restarts: Optional[int] = typer.Option(None, min=1, help=_RESTARTS_HELP),
                  backend: str = typer.Option("recorded", help="who writes the plan: " + _BACKEND_HELP),
                  model: Optional[str] = typer.Option(None, help=_MODEL_HELP),
                  base_url: Optional[str] = typer.Option(None, help=_BASE_URL_HELP),
                  out: Path = typer.Option(..., help="run directory (a rerun continues what is there)")) -> None:
    """Manipulation grounding (Table 2): demos, replays in MuJoCo, training with the dynamics loss,
    ablations, mode accuracy against the appendix rules, plots. Needs the [robosuite] extra."""
    from dataclasses import replace

    from modeground.domains.robosuite.probes import ProbeConfig
    from modeground.llm.planner import LLMConfig
    from modeground.pipeline_manipulation import ManipulationRunConfig, run_manipulation

    with _user_errors():
        config = ManipulationRunConfig.for_task(task, seed, push_releases, demos=demos, replays=replays, workers=workers,
                                                probes=ProbeConfig(rounds=probe_rounds),
                                                llm=LLMConfig(backend=backend, model=model, base_url=base_url))
        config = replace(config, train=_train_config(seed, epochs, hypotheses, config.train, restarts=restarts))
        with _progress("", config.train.total_epochs) as update:
            results = run_manipulation(config, out, progress=update)
    summary = {"mode_accuracy": results["mode_accuracy"],
               **{f"{k}_accuracy": v["mode_accuracy"] for k, v in results["ablations"].items()},
               "replay_success_fraction": results["replay_success_fraction"]}
    print(json.dumps({k: round(v, 4) for k, v in summary.items()} | {"out": str(out)}))


@app.command()
def rollout(task: Path = typer.Option(..., help="nav task file"),
            model: Path = typer.Option(..., help="model directory (the grounding classifier)"),
            policy: str = typer.Option("glide_planning", help="bc | glide_bc | glide_planning"),
            episodes: int = typer.Option(100, min=1), perturb: bool = typer.Option(False, help="external perturbations"),
            seed: int = typer.Option(0), seeds: int = typer.Option(1, min=1, help="training seeds of the policy"),
            demos: Optional[Path] = typer.Option(None, help="demonstrations (default: demos.npz beside MODEL)"),
            max_steps: int = typer.Option(1500, min=1, help="steps before an episode times out"),
            video: Optional[Path] = typer.Option(None, help="save episode --video-episode as .gif or .mp4"),
            video_episode: int = typer.Option(0, help="which episode the video and --plot show"),
            plot: Optional[Path] = typer.Option(None, help="save that episode as a figure (.png, .pdf)"),
            out: Optional[Path] = typer.Option(None, help="write the results as JSON here too")) -> None:
    """Run a policy for N episodes and report its success rate and its failures."""
    from modeground.data import TrajectorySet
    from modeground.domains.nav.policies import METHODS, PolicyEvalConfig, make_policy, run_episodes, summarise
    from modeground.pipeline import load_segmenter

    with _user_errors():
        if policy not in METHODS:
            raise InputError(f"option '--policy' is {policy!r}; expected one of {', '.join(METHODS)}")
        if not 0 <= video_episode < episodes:
            raise InputError(f"option '--video-episode' is {video_episode}; expected 0..{episodes - 1} (one of the episodes)")
        if video is not None and video.suffix not in (".gif", ".mp4"):
            raise InputError(f"option '--video' is {str(video)!r}; expected a .gif or .mp4 file")
        nav = _load_task(task)
        classifier, spec = load_segmenter(model)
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
    from modeground.pipeline import plot_rollout_episode

    _, _, grid = nav.grid()
    predicted_map = classifier.predict(grid)
    if plot is not None:
        plot_rollout_episode(nav, classifier, spec, result, episode, plot, predicted_map, policy)
    if video is not None:
        states = result.trajectories[episode, : result.lengths[episode]]
        plots.save_episode_animation(nav, states, classifier.predict(states), video, predicted_map)


if __name__ == "__main__":
    app()
