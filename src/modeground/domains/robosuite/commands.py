"""``modeground run robosuite`` and ``modeground rollout robosuite`` (registered on the
``modeground`` command by :func:`register`)."""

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
    finish_run_config,
    print_run,
    run_with_progress,
    user_errors,
)
from modeground.domains.robosuite.domain import RobosuiteDomain
from modeground.domains.robosuite.policies import PolicySettings
from modeground.errors import InputError

ROBOSUITE_RUN = RobosuiteDomain.run_config("lift")  # the defaults the options show
POLICY = PolicySettings()
CONDITIONING_OPTION = typer.Option(None, help="how GLiDE+BC's policy reads the mode: 'input' (one network, the mode "
                                   "one-hot beside the features) or 'split' (one network per mode on that mode's "
                                   "steps, the paper's per-mode BC); default: the task's (input on lift, else split)")
CHUNK_OPTION = typer.Option(None, min=1, help="commands both policies predict per step, played as the mean of the "
                            "overlapping predictions; 1: the next command only (the paper's); default: the task's "
                            "(5 on can and square, 1 on lift)")


def register(run_app: typer.Typer, rollout_app: typer.Typer) -> None:
    run_app.command("robosuite")(run_robosuite)
    rollout_app.command("robosuite")(rollout_robosuite)


def run_robosuite(task: str = typer.Option(..., help="lift, can or square"), seed: int = typer.Option(0),
                  demos: Optional[int] = typer.Option(None, min=1, help="scripted demonstrations (default "
                                                      f"{ROBOSUITE_RUN.demos})"),
                  demos_file: Optional[Path] = typer.Option(None, help=DEMOS_FILE_HELP + " (robomimic low-dim "
                                                            "HDF5; robomimic's own files are read too)"),
                  replays: Optional[int] = typer.Option(None, min=1, help="perturbed replays, labelled by the "
                                                        f"simulator (default {ROBOSUITE_RUN.replays.count})"),
                  workers: Optional[int] = typer.Option(None, min=1, help="simulator processes for the replays "
                                                        f"(default {ROBOSUITE_RUN.workers})"),
                  executor: str = EXECUTOR_OPTION, address: Optional[str] = ADDRESS_OPTION,
                  push_releases: Optional[int] = typer.Option(None, min=0, help="push+release replays per "
                                                              "demonstration, begun in the last 30 steps of its "
                                                              "hold (default: the task's, 8 for square, else 0)"),
                  probe_rounds: int = typer.Option(0, min=0, help="rounds of release probes at a trained "
                                                   "classifier's mode boundaries before the final training"),
                  ablations: Optional[str] = typer.Option(None, help=ABLATIONS_HELP + " (default all)"),
                  policies: bool = typer.Option(False, help="also evaluate BC and GLiDE+BC clean, perturbed and "
                                                "after a drop (Table 3)"),
                  episodes: int = typer.Option(POLICY.episodes, min=1, help="policy episodes per setting and seed"),
                  policy_seeds: int = typer.Option(POLICY.seeds, min=1, help="training seeds of the policies"),
                  policy_demos: int = typer.Option(POLICY.demos, min=1, help="scripted demonstrations the "
                                                   "policies learn from (not the grounding's)"),
                  attractors: str = typer.Option(POLICY.attractors, help="GLiDE+BC's attractors: 'goal' (at the "
                                                 "plan's goal feature of each mode) or 'eef' (the authors')"),
                  replan: bool = typer.Option(True, help="on a setback, ask the LLM which mode to resume"),
                  conditioning: Optional[str] = CONDITIONING_OPTION, chunk: Optional[int] = CHUNK_OPTION,
                  observations: str = typer.Option("state", help="what the grounding classifier reads: state "
                                                   "(the features), image (agentview and eye-in-hand images) or "
                                                   "mask (the object's mask in the eye-in-hand view), the last two "
                                                   "with the end effector's pose and the gripper, by a CNN"),
                  image_size: int = typer.Option(84, help="the camera images' side in pixels"),
                  image_encoder: Optional[str] = IMAGE_ENCODER_OPTION,
                  keypoint_updates: Optional[int] = KEYPOINT_UPDATES_OPTION,
                  image_restarts: Optional[int] = IMAGE_RESTARTS_OPTION,
                  keypoint_components: Optional[int] = KEYPOINT_COMPONENTS_OPTION,
                  background_subtraction: Optional[bool] = BACKGROUND_SUBTRACTION_OPTION,
                  epochs: Optional[int] = EPOCHS_OPTION, hypotheses: Optional[int] = HYPOTHESES_OPTION,
                  restarts: Optional[int] = RESTARTS_OPTION,
                  budget: Optional[int] = BUDGET_OPTION, sampling: str = SAMPLING_OPTION,
                  sampling_rounds: int = SAMPLING_ROUNDS_OPTION, uncertainty: str = UNCERTAINTY_OPTION,
                  aim_on: Optional[str] = AIM_ON_OPTION,
                  spec: Optional[Path] = SPEC_OPTION,
                  backend: str = BACKEND_OPTION,
                  model: Optional[str] = MODEL_OPTION,
                  base_url: Optional[str] = BASE_URL_OPTION,
                  out: Path = RUN_OUT_OPTION) -> None:
    """Manipulation grounding (Table 2): demos, replays in MuJoCo, training with the dynamics loss,
    ablations, mode accuracy against the appendix rules, plots. Needs the [robosuite] extra."""
    from dataclasses import replace

    from modeground.domains.robosuite.domain import RobosuiteSettings

    with user_errors():
        if budget is not None and (replays or probe_rounds):
            raise InputError("give either '--budget' or '--replays'/'--probe-rounds'")
        policy = PolicySettings.for_task(task, conditioning, chunk, episodes=episodes, seeds=policy_seeds,
                                         demos=policy_demos, attractors=attractors, replan=replan)
        config = RobosuiteDomain.run_config(task, seed, push_releases, observations, image_encoder)
        domain = RobosuiteDomain(RobosuiteSettings.for_task(
            task, push_releases, policies=policies, policy=policy, observations=observations, image_size=image_size,
            render_workers=workers or config.workers))
        config = replace(config, replays=replace(config.replays, count=replays or config.replays.count),
                         probes=replace(config.probes, rounds=probe_rounds))
        config = finish_run_config(config, domain, seed, ablations=ablations, epochs=epochs, hypotheses=hypotheses,
                                    restarts=restarts, backend=backend, model=model, base_url=base_url,
                                    demos_file=demos_file, spec=spec, workers=workers, demos=demos,
                                    executor=executor, address=address,
                                    budget=budget, sampling=sampling, sampling_rounds=sampling_rounds,
                                    uncertainty=uncertainty, aim_on=aim_on,
                                    image=ImageOptions(image_encoder, keypoint_updates, image_restarts,
                                                       keypoint_components, background_subtraction))
        results = run_with_progress(domain, config, out)
    print_run(results, out, ("mode_accuracy", "replay_success_fraction"), "mode_accuracy", "_accuracy")


def rollout_robosuite(run: Path = typer.Option(..., help="a 'run robosuite' folder: its grounding, spec and task"),
                      policy: str = typer.Option("glide_bc", help="bc | glide_bc"),
                      setting: str = typer.Option("perturbed", help="clean | perturbed | drop"),
                      episodes: int = typer.Option(10, min=1), policy_seeds: int = typer.Option(1, min=1),
                      horizon: int = typer.Option(POLICY.horizon, min=1, help="steps before an episode ends"),
                      policy_demos: int = typer.Option(POLICY.demos, min=1, help="scripted demonstrations the "
                                                       "policy learns from (those of 'run --policies' when there)"),
                      attractors: str = typer.Option(POLICY.attractors, help="'goal' or 'eef' (the authors')"),
                      replan: bool = typer.Option(True, help="on a setback, ask the LLM which mode to resume"),
                      conditioning: Optional[str] = CONDITIONING_OPTION, chunk: Optional[int] = CHUNK_OPTION,
                      workers: int = typer.Option(2, min=1, help="simulator processes"),
                      executor: str = EXECUTOR_OPTION, address: Optional[str] = ADDRESS_OPTION,
                      video: Optional[Path] = typer.Option(None, help="save episode --video-episode as .mp4 "
                                                           "(agentview, headless; mode bars under it)"),
                      video_episode: int = typer.Option(0, min=0, help="which episode the video shows"),
                      out: Optional[Path] = typer.Option(None, help="write the results as JSON here too")) -> None:
    """Run BC or GLiDE+BC of a robosuite run for N episodes (the run's learned classifier
    picks GLiDE+BC's modes) and report the success rate, the monitor's events and each
    failure's explanation."""
    from dataclasses import replace

    from modeground.domains.robosuite.rollout_command import rollout_run
    from modeground.execute import Executor

    with user_errors():
        settings = replace(POLICY, episodes=episodes, seeds=policy_seeds, demos=policy_demos, attractors=attractors,
                           replan=replan, horizon=horizon)
        report = rollout_run(run, policy, setting, settings, Executor(workers, executor, address), video,
                             video_episode, conditioning, chunk)
        if out is not None:
            from modeground.io import write_json_atomic

            write_json_atomic(out, report)
    print(json.dumps({k: report[k] for k in ("policy", "setting", "episodes", "seeds", "success", "ci95")}
                     | {"failures": [f["text"] for f in report["failures"][:3]], "video": report.get("video")}))
