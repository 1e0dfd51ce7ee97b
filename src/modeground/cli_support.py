"""What every ``modeground`` command shares: one-sentence errors, progress bars, the
training and run options, and the one JSON line a run prints. The domains' own commands
(``domains/<name>/commands.py``) are built from these."""

from __future__ import annotations

import json
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from modeground.config import RunConfig
from modeground.errors import InputError, LLMError

LOOP_RUN = RunConfig()  # the run loop's defaults, which the options show
console = Console(stderr=True)


@contextmanager
def user_errors():
    try:
        yield
    except InputError as err:
        console.print(f"[red]error:[/red] {err}", highlight=False, soft_wrap=True)
        raise typer.Exit(2)
    except LLMError as err:
        console.print(f"[red]error:[/red] {err}", highlight=False, soft_wrap=True)
        raise typer.Exit(1)


@contextmanager
def progress_bar(description: str, total: int):
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TextColumn("{task.fields[note]}"))
    with Progress(*columns, console=console, transient=False, disable=not console.is_terminal) as bar:
        tasks: dict[str, int] = {}

        def update(name: str, done: int, total_: int = total, note: str = "") -> None:
            if name not in tasks:
                tasks[name] = bar.add_task(f"{description} {name}".strip(), total=total_, note="")
            bar.update(tasks[name], completed=done, note=note)

        yield update


RESTARTS_HELP = ("independent races (seeds seed, seed+1, ...) trained to the end; the lowest final training loss is "
                 "kept (default 1; run robosuite: 2)")


FAILURE_LOSS_HELP = ("L_fail: 'paper' (clipped at -1, weight 1) or 'log' (max(0, -log E), weight 0.5; "
                      "history/nav-measurements.md)")


BACKEND_HELP = "recorded | openai (any OpenAI-compatible endpoint) | anthropic"


MODEL_HELP = "model name (default: gpt-4o for openai, claude-sonnet-4-5 for anthropic)"


BASE_URL_HELP = "endpoint URL, e.g. http://localhost:11434/v1 (Ollama) or http://localhost:8000/v1 (vLLM)"


ABLATIONS_HELP = "methods trained beside GLiDE: all, none, or names comma separated"


DEMOS_FILE_HELP = "demonstrations from a file instead of scripted ones"


SPEC_HELP = "a task spec file to use instead of asking the LLM"


@dataclass(frozen=True)
class ImageOptions:
    """A command's options for training on images; None keeps the domain's default
    (``TrainConfig.image_encoder``, ``keypoint_updates``, ``image_restarts``,
    ``keypoint_components`` and ``image_background``)."""

    encoder: Optional[str] = None
    keypoint_updates: Optional[int] = None
    restarts: Optional[int] = None
    keypoint_components: Optional[int] = None
    background_subtraction: Optional[bool] = None

    def applied(self, config):
        """``config`` with the options given. ``--image-encoder end-to-end`` alone is the
        paper's CNN, on the colour image: a domain's background subtraction goes with its
        frozen keypoint encoder unless asked for."""
        from dataclasses import replace

        background = self.background_subtraction
        if background is None and self.encoder == "end-to-end":
            background = False
        given = {"image_encoder": self.encoder, "keypoint_updates": self.keypoint_updates,
                 "image_restarts": self.restarts, "keypoint_components": self.keypoint_components,
                 "image_background": background}
        return replace(config, **{name: value for name, value in given.items() if value is not None})


def train_config(seed: int, epochs: Optional[int], hypotheses: Optional[int], base=None,
                  failure_loss: Optional[str] = None, restarts: Optional[int] = None,
                  initial_mode_prior: Optional[float] = None, outcome_weight: Optional[float] = None,
                  image: ImageOptions = ImageOptions()):
    """``base`` (default: ``TrainConfig()``, what ``modeground train`` uses) with the command's overrides."""
    from dataclasses import replace

    from modeground.grounding.train import FAILURE_LOSSES, TrainConfig, with_failure_loss

    config = replace(base or TrainConfig(), seed=seed)
    if failure_loss is not None:
        if failure_loss not in FAILURE_LOSSES:
            raise InputError(f"option '--failure-loss' is {failure_loss!r}; expected one of "
                             f"{', '.join(FAILURE_LOSSES)}")
        config = with_failure_loss(config, failure_loss)
    if epochs is not None:  # exactly as many, whatever the set's size (no min_updates)
        config = replace(config, epochs=epochs, race_epochs=min(config.race_epochs, epochs), min_updates=0)
    if hypotheses is not None:
        config = replace(config, hypotheses=hypotheses)
    if restarts is not None:
        config = replace(config, restarts=restarts)
    if initial_mode_prior is not None:
        config = replace(config, weights=replace(config.weights, initial_mode_prior=initial_mode_prior))
    if outcome_weight is not None:
        config = replace(config, weights=replace(config.weights, outcome=outcome_weight))
    return image.applied(config)


def ablation_names(value: Optional[str], domain) -> tuple[str, ...]:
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


def finish_run_config(config, domain, seed: int, *, ablations: Optional[str], epochs, hypotheses, restarts,
                       failure_loss=None, backend: str, model, base_url, demos_file, spec, workers=None, demos=None,
                       budget=None, sampling="uniform", sampling_rounds=3, uncertainty="auto", executor="process",
                       address=None, initial_mode_prior=None, outcome_weight=None, aim_on=None,
                       image: ImageOptions = ImageOptions()):
    """The domain's defaults (``config``) with the options a user gave; a ``budget`` replaces
    the domain's replay counts and probe rounds (:func:`modeground.config.with_budget`)."""
    from dataclasses import replace

    from modeground.config import with_budget
    from modeground.llm.planner import LLMConfig

    if budget is not None:
        config = with_budget(config, budget, sampling, sampling_rounds)
        config = replace(config, probes=replace(config.probes, measure=uncertainty))
    elif sampling != "uniform":
        raise InputError(f"option '--sampling {sampling}' splits a '--budget'; give one")

    if aim_on is not None:
        config = replace(config, probes=replace(config.probes, aim_on=aim_on))
    changes = {"train": train_config(seed, epochs, hypotheses, config.train, failure_loss, restarts,
                                     initial_mode_prior, outcome_weight, image),
               "llm": LLMConfig(backend=backend, model=model, base_url=base_url),
               "demos_file": str(demos_file) if demos_file else None, "spec_file": str(spec) if spec else None,
               "executor": executor, "address": address}
    if ablations is not None:
        changes["ablations"] = ablation_names(ablations, domain)
    if workers is not None:
        changes["workers"] = workers
    if demos is not None:
        changes["demos"] = demos
    return replace(config, **changes)


def run_with_progress(domain, config, out: Path) -> dict:
    from modeground.run import run

    with progress_bar("", config.train.total_epochs) as update:
        return run(domain, config, out, progress=update)


def print_run(results: dict, out: Path, keys: tuple[str, ...], ablation_key: str, suffix: str) -> None:
    summary = {k: results[k] for k in keys if results.get(k) is not None}
    summary.update({f"{k}{suffix}": v[ablation_key] for k, v in results.get("ablations", {}).items()})
    for name, block in results.get("policies", {}).items():
        if isinstance(block, dict) and "success" in block:  # a method's cell, not the run's totals
            summary.update({f"{name}_{key}": block[key] for key in ("success", "success_perturbed", "drop_recovery")
                            if block.get(key) is not None})
    print(json.dumps({k: round(v, 4) for k, v in summary.items()} | {"out": str(out)}))


# options every run command takes, declared once (typer reads them as parameter defaults)
EPOCHS_OPTION = typer.Option(None, min=1, help="training epochs, exactly (default: the domain's schedule, which keeps "
                                                "its optimizer steps on a small set)")
HYPOTHESES_OPTION = typer.Option(None, min=1)
RESTARTS_OPTION = typer.Option(None, min=1, help=RESTARTS_HELP)
SPEC_OPTION = typer.Option(None, help=SPEC_HELP)
BACKEND_OPTION = typer.Option("recorded", help="who writes the plan: " + BACKEND_HELP)
MODEL_OPTION = typer.Option(None, help=MODEL_HELP)
BASE_URL_OPTION = typer.Option(None, help=BASE_URL_HELP)
EXECUTOR_OPTION = typer.Option("process", help="what runs the replays and rollouts: serial, process (a pool of "
                               "--workers processes) or ray (the [ray] extra); the same results on each")
ADDRESS_OPTION = typer.Option(None, help="an existing Ray cluster's address (with --executor ray); default: a local "
                              "Ray of --workers CPUs")
RUN_OUT_OPTION = typer.Option(..., help="run directory (a rerun with the same settings continues it)")
BUDGET_OPTION = typer.Option(None, min=1, help="oracle calls (labelled replays) the training may use, all kept; "
                             "replaces the replay counts and probe rounds, split by --sampling")
SAMPLING_OPTION = typer.Option("uniform", help="how --budget is spent: uniform (every replay uniform), active "
                               "(40 %% uniform, then rounds aimed where a committee of hypotheses is unsure) or "
                               "boundary (rounds aimed at the learned boundaries)")
SAMPLING_ROUNDS_OPTION = typer.Option(3, min=1, help="aimed rounds of --sampling active|boundary")
AIM_ON_OPTION = typer.Option(None, help="what the grounding that aims the rounds of --sampling active|boundary "
                             "reads: observations (the run's own: images on an image run) or states (a state "
                             "classifier aims, and the CNN trains once); default: the run's")
IMAGE_ENCODER_OPTION = typer.Option(None, help="how an image run's CNN encoder learns: end-to-end (by the GLiDE "
                                    "losses, the paper's) or keypoints (pretrained, without labels, to redraw "
                                    "each image from its keypoints, then frozen); default: the domain's")
KEYPOINT_UPDATES_OPTION = typer.Option(None, min=1, help="Adam steps of the keypoint autoencoder that "
                                       "--image-encoder keypoints pretrains (default 3000: one to two minutes of 64 x 64 "
                                       "images on 2 CPU cores)")
IMAGE_RESTARTS_OPTION = typer.Option(None, min=1, help="restarts of an image run's CNN alone, the lowest final "
                                    "training loss kept; with --image-encoder keypoints they share one pretrained "
                                    "encoder and differ in their heads (default: --restarts)")
KEYPOINT_COMPONENTS_OPTION = typer.Option(None, min=0, help="with --image-encoder keypoints, the heads read this "
                                          "many principal components of the frozen keypoints, whitened (0: every "
                                          "keypoint; default: the domain's)")
BACKGROUND_SUBTRACTION_OPTION = typer.Option(
    None, "--background-subtraction/--no-background-subtraction",
    help="the CNN reads each pixel's change from the still scene (the training images' median), as a share of the "
         "largest change seen there, instead of the colour image: for a fixed camera over a still scene "
         "(default: the domain's)")
UNCERTAINTY_OPTION = typer.Option("auto", help="what --sampling active aims at: outcome (replays whose success "
                                  "the committee of hypotheses splits on; domains that foresee a replay's states), "
                                  "disagreement (states whose mode it splits on), entropy (of its beliefs); auto: "
                                  "outcome where the domain foresees, else disagreement")
