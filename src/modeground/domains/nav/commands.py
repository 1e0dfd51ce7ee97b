"""The 2D domain's commands: ``nav new``, ``nav demos``, ``augment``, ``evaluate``,
``rollout nav`` and ``run nav`` (registered on the ``modeground`` command by :func:`register`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from modeground.cli_support import (
    ABLATIONS_HELP,
    ADDRESS_OPTION,
    AIM_ON_OPTION,
    BACKEND_OPTION,
    BACKGROUND_SUBTRACTION_OPTION,
    BASE_URL_OPTION,
    BUDGET_OPTION,
    DEMOS_FILE_HELP,
    EPOCHS_OPTION,
    EXECUTOR_OPTION,
    FAILURE_LOSS_HELP,
    HYPOTHESES_OPTION,
    IMAGE_ENCODER_OPTION,
    IMAGE_RESTARTS_OPTION,
    KEYPOINT_COMPONENTS_OPTION,
    KEYPOINT_UPDATES_OPTION,
    MODEL_OPTION,
    RESTARTS_OPTION,
    RUN_OUT_OPTION,
    SAMPLING_OPTION,
    SAMPLING_ROUNDS_OPTION,
    SPEC_OPTION,
    UNCERTAINTY_OPTION,
    ImageOptions,
    console,
    finish_run_config,
    print_run,
    run_with_progress,
    user_errors,
)
from modeground.domains.nav.domain import NavDomain, NavSettings
from modeground.errors import InputError

# the defaults the options show, from the config dataclasses (the one place they are written)
NAV_RUN, NAV_IMAGE_RUN, NAV_SETTINGS = NavDomain.run_config(), NavDomain.run_config(observations="image"), NavSettings()
nav_app = typer.Typer(help="The 2D polygon navigation domain.", no_args_is_help=True)


def register(app: typer.Typer, run_app: typer.Typer, rollout_app: typer.Typer) -> None:
    app.add_typer(nav_app, name="nav")
    nav_app.command("new")(nav_new)
    nav_app.command("demos")(nav_demos)
    app.command()(augment)
    app.command()(evaluate)
    rollout_app.command("nav")(rollout)
    run_app.command("nav")(run_nav)


def load_task(path: Path):
    from modeground.domains.nav.task import PolygonTask

    return PolygonTask.load(path)


def nav_new(modes: int = typer.Option(5, min=2, help="number of modes K (free space + K-1 polygons)"),
            seed: int = typer.Option(0, help="random seed"),
            out: Path = typer.Option(..., help="task file to write (JSON)")) -> None:
    """Generate a random chain of connected convex polygons."""
    from modeground.domains.nav.generator import generate_task

    with user_errors():
        generate_task(modes, seed).save(out)
    console.print(f"wrote {out} ({modes} modes, seed {seed})")


def nav_demos(task: Path = typer.Option(..., help="task file"), n: int = typer.Option(6, min=1, help="number of demos"),
              seed: int = typer.Option(0), length: int = typer.Option(100, min=2, help="states per demo (T)"),
              out: Path = typer.Option(..., help="trajectory file to write (.npz)")) -> None:
    """Scripted successful demonstrations."""
    from modeground.domains.nav.demos import scripted_demos

    with user_errors():
        demos = scripted_demos(load_task(task), n, seed=seed, length=length)
        demos.save(out)
    console.print(f"wrote {out}: {n} demonstrations of {length} states")


def augment(task: Path = typer.Option(..., help="task file"), demos: Path = typer.Option(..., help="demonstrations (.npz)"),
            n_success: int = typer.Option(500, min=1), n_fail: int = typer.Option(500, min=1), seed: int = typer.Option(0),
            perturbation: str = typer.Option("detour", help="detour | impulse | mixed"),
            out: Path = typer.Option(..., help="trajectory file to write (.npz)")) -> None:
    """Perturbed demo replays labelled by the task's success oracle."""
    from modeground.data import TrajectorySet
    from modeground.domains.nav.domain import augment as run_augment

    with user_errors():
        nav = load_task(task)
        demo_set = TrajectorySet.load(demos)
        data, report = run_augment(nav, demo_set, n_success, n_fail, seed, perturbation)
        data.save(out)
    print(json.dumps({"out": str(out), "n_success": n_success, "n_fail": n_fail,
                      "raw_success_fraction": round(report.raw_success_fraction, 4), "generated": report.generated}))


def evaluate(task: Path = typer.Option(..., help="nav task file (ground truth)"),
             model: Path = typer.Option(..., help="model directory"),
             data: Optional[Path] = typer.Option(None, help="held-out labelled trajectories for label accuracy")) -> None:
    """Mode overlap, mIoU and label accuracy as JSON."""
    from modeground.data import TrajectorySet
    from modeground.domains.nav.domain import NavGroundTruth
    from modeground.metrics import label_accuracy

    with user_errors():
        nav = load_task(task)
        segmenter, spec = load_nav_model(model, nav)
        result = NavGroundTruth(nav).metrics(segmenter.predict)
        if data:
            trajectories = check_nav_states(TrajectorySet.load(data), data)
            result["label_accuracy"] = label_accuracy(segmenter.predict(trajectories.states), trajectories.success,
                                                      (spec or nav.spec()).feasibility_matrix(), trajectories.lengths)
    print(json.dumps({k: round(v, 4) for k, v in result.items()}))


def check_nav_states(trajectories, path: Path):
    """``trajectories``, if their states are the 2D task's (x, y) positions."""
    if trajectories.states.shape[2] != 2:
        raise InputError(f"field 'states' has shape {trajectories.states.shape}; a 2D task's states are (N, T, 2) "
                         "positions (x, y)", str(path))
    return trajectories


def load_nav_model(directory: Path, task=None):
    """A saved segmenter and its spec, if it reads the 2D task's two columns; an image
    classifier, seen through the task's camera, where ``task`` is given (the policies,
    which pass none, read a state classifier)."""
    from modeground.domains.nav.render import TopDownCamera
    from modeground.grounding.fit import Grounding, input_width, load_segmenter
    from modeground.grounding.vision import ImageModeClassifier

    segmenter, spec = load_segmenter(directory)
    if isinstance(segmenter, ImageModeClassifier):
        if task is None:
            raise InputError("the model is an image classifier; the 2D policies read a state classifier (a run "
                             "with '--observations image' has one in ablations/states)", str(directory))
        camera = TopDownCamera(task, segmenter.config.image_shape[0])
        return Grounding(segmenter, spec or task.spec(), ("x", "y"), ("x", "y"), camera), spec
    if input_width(segmenter) != 2:
        raise InputError(f"the model reads states of {input_width(segmenter)} columns; a 2D task's states have 2 "
                         "(x, y): it was trained on other data", str(directory))
    return segmenter, spec


def run_nav(task: Optional[Path] = typer.Option(None, help="nav task file"),
            modes: Optional[int] = typer.Option(None, min=2, help="generate a task with this many modes instead"),
            seed: int = typer.Option(0),
            ablations: Optional[str] = typer.Option(None, help=ABLATIONS_HELP + " (default none; all: the paper's "
                                                    "ablations and the k-means baseline)"),
            policies: bool = typer.Option(False, help="also evaluate BC, GLiDE+BC and GLiDE+Planning (Table 1)"),
            episodes: Optional[int] = typer.Option(None, min=1, help="episodes per policy, setting and training seed "
                                                   f"(default {NAV_SETTINGS.policy.episodes})"),
            policy_seeds: Optional[int] = typer.Option(None, min=1, help="training seeds of the policies "
                                                       f"(default {NAV_SETTINGS.policy.seeds})"),
            demos: Optional[int] = typer.Option(None, min=1, help="scripted demonstrations "
                                                f"(default {NAV_RUN.demos})"),
            demos_file: Optional[Path] = typer.Option(None, help=DEMOS_FILE_HELP + " (a trajectory .npz)"),
            workers: Optional[int] = typer.Option(None, min=1, help="replay processes (the same replays whatever "
                                                  f"the count; default {NAV_RUN.workers})"),
            executor: str = EXECUTOR_OPTION, address: Optional[str] = ADDRESS_OPTION,
            n_success: Optional[int] = typer.Option(None, min=1, help="successful training replays "
                                                    f"(default {NAV_RUN.replays.successes}; on images "
                                                    f"{NAV_IMAGE_RUN.replays.successes})"),
            n_fail: Optional[int] = typer.Option(None, min=1, help="failing training replays "
                                                 f"(default {NAV_RUN.replays.failures}; on images "
                                                 f"{NAV_IMAGE_RUN.replays.failures})"),
            epochs: Optional[int] = EPOCHS_OPTION, hypotheses: Optional[int] = HYPOTHESES_OPTION,
            restarts: Optional[int] = RESTARTS_OPTION,
            failure_loss: str = typer.Option("log", help=FAILURE_LOSS_HELP),
            initial_mode_prior: Optional[float] = typer.Option(
                None, min=0.0, help="weight of the prior that a state no label reaches is in the first mode "
                f"(default {NAV_RUN.train.weights.initial_mode_prior})"),
            refine_rounds: Optional[int] = typer.Option(None, min=0, help="rounds of probes of the learned boundaries, "
                                                        "each followed by fine-tuning (beyond the paper; 0: the "
                                                        f"paper's single round; default "
                                                        f"{NAV_RUN.probes.rounds}, on images "
                                                        f"{NAV_IMAGE_RUN.probes.rounds})"),
            budget: Optional[int] = BUDGET_OPTION, sampling: str = SAMPLING_OPTION,
            sampling_rounds: int = SAMPLING_ROUNDS_OPTION, uncertainty: str = UNCERTAINTY_OPTION,
            aim_on: Optional[str] = AIM_ON_OPTION,
            observations: str = typer.Option(NAV_SETTINGS.observations, help="what the grounding classifier reads: "
                                             "state (x, y) or image (a top-down camera image, classified by a CNN; "
                                             "the state classifier is trained beside it)"),
            image_size: int = typer.Option(NAV_SETTINGS.image_size, help="the camera image's side in pixels"),
            image_encoder: Optional[str] = IMAGE_ENCODER_OPTION,
            keypoint_updates: Optional[int] = KEYPOINT_UPDATES_OPTION,
            image_restarts: Optional[int] = IMAGE_RESTARTS_OPTION,
            keypoint_components: Optional[int] = KEYPOINT_COMPONENTS_OPTION,
            background_subtraction: Optional[bool] = BACKGROUND_SUBTRACTION_OPTION,
            spec: Optional[Path] = SPEC_OPTION,
            backend: str = BACKEND_OPTION,
            model: Optional[str] = MODEL_OPTION,
            base_url: Optional[str] = BASE_URL_OPTION,
            out: Path = RUN_OUT_OPTION) -> None:
    """The whole 2D loop: task, demos, perturbations, training, evaluation, plots."""
    from dataclasses import replace

    from modeground.config import ReplayBudget
    from modeground.domains.nav.generator import generate_task

    with user_errors():
        if (task is None) == (modes is None):
            raise InputError("give exactly one of '--task' and '--modes'")
        nav = load_task(task) if task else generate_task(modes, seed)
        defaults, settings = NavDomain.run_config(seed, observations), NavSettings()
        policy = replace(settings.policy, episodes=episodes or settings.policy.episodes,
                         seeds=policy_seeds or settings.policy.seeds)
        domain = NavDomain(nav, replace(settings, policies=policies, policy=policy, observations=observations,
                                        image_size=image_size))
        if budget is not None and (n_success or n_fail or refine_rounds is not None):
            raise InputError("give either '--budget' or '--n-success'/'--n-fail'/'--refine-rounds'")
        counts = ReplayBudget(successes=n_success or defaults.replays.successes,
                              failures=n_fail or defaults.replays.failures)
        rounds = defaults.probes.rounds if refine_rounds is None else refine_rounds
        config = replace(defaults, replays=counts, probes=replace(defaults.probes, rounds=rounds, budget=counts))
        config = finish_run_config(config, domain, seed, ablations=ablations, epochs=epochs, hypotheses=hypotheses,
                                    restarts=restarts, failure_loss=failure_loss, backend=backend, model=model,
                                    base_url=base_url, demos_file=demos_file, spec=spec, demos=demos,
                                    workers=workers, budget=budget, sampling=sampling,
                                    executor=executor, address=address,
                                    sampling_rounds=sampling_rounds, uncertainty=uncertainty,
                                    initial_mode_prior=initial_mode_prior, aim_on=aim_on,
                                    image=ImageOptions(image_encoder, keypoint_updates, image_restarts,
                                                       keypoint_components, background_subtraction))
        results = run_with_progress(domain, config, out)
    print_run(results, out, ("mode_overlap", "mode_miou", "label_accuracy", "train_seconds"), "mode_overlap",
               "_overlap")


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
    with user_errors():
        if policy not in METHODS:
            raise InputError(f"option '--policy' is {policy!r}; expected one of {', '.join(METHODS)}")
        if not 0 <= video_episode < episodes:
            raise InputError(f"option '--video-episode' is {video_episode}; expected 0..{episodes - 1} (one of the episodes)")
        if video is not None and video.suffix not in (".gif", ".mp4"):
            raise InputError(f"option '--video' is {str(video)!r}; expected a .gif or .mp4 file")
        nav = load_task(task)
        classifier, spec = load_nav_model(model)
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
