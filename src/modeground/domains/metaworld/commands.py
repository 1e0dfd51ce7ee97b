"""``modeground run metaworld`` (registered on the ``modeground`` command by :func:`register`)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from modeground.cli_support import (
    ABLATIONS_HELP,
    ADDRESS_OPTION,
    BACKEND_OPTION,
    BASE_URL_OPTION,
    BUDGET_OPTION,
    EPOCHS_OPTION,
    EXECUTOR_OPTION,
    HYPOTHESES_OPTION,
    MODEL_OPTION,
    RESTARTS_OPTION,
    RUN_OUT_OPTION,
    SAMPLING_OPTION,
    SAMPLING_ROUNDS_OPTION,
    SPEC_OPTION,
    UNCERTAINTY_OPTION,
    finish_run_config,
    print_run,
    run_with_progress,
    user_errors,
)
from modeground.domains.metaworld.domain import STOP_PROBE_ROUNDS, MetaWorldDomain
from modeground.domains.metaworld.tasks import TASKS

METAWORLD_RUN = MetaWorldDomain.run_config(stop_probes=False)  # the defaults the options show, without stop probes
STOP_PROBE_TASKS = " and ".join(name for name, task in TASKS.items() if task.stop_probes)
STOP_PROBE_RUN = MetaWorldDomain.run_config(stop_probes=True)


def register(run_app: typer.Typer) -> None:
    run_app.command("metaworld")(run_metaworld)


def run_metaworld(task: str = typer.Option(..., help=", ".join(TASKS)), seed: int = typer.Option(0),
                  demos: Optional[int] = typer.Option(None, min=1, help="expert demonstrations (default "
                                                      f"{METAWORLD_RUN.demos})"),
                  demos_file: Optional[Path] = typer.Option(None, help="successful demonstrations to use instead "
                                                            "of recording them (a run's demos.hdf5)"),
                  replays: Optional[int] = typer.Option(None, min=1, help="perturbed replays, labelled by "
                                                        "Meta-World's success (default "
                                                        f"{METAWORLD_RUN.replays.count})"),
                  workers: Optional[int] = typer.Option(None, min=1, help="simulator processes for the replays "
                                                        f"(default {METAWORLD_RUN.workers})"),
                  executor: str = EXECUTOR_OPTION, address: Optional[str] = ADDRESS_OPTION,
                  probe_rounds: Optional[int] = typer.Option(None, min=0, help="rounds of release probes at a "
                                                             "trained classifier's mode boundaries before the final "
                                                             f"training (default: {STOP_PROBE_ROUNDS} with stop "
                                                             "probes, else 0)"),
                  stop_probes: Optional[bool] = typer.Option(None, help="the probe rounds also stop the hand around "
                                                             "the grounding's change into the last mode, and the "
                                                             "outcome loss learns where stopping succeeds (weight 3, "
                                                             "no initial-mode prior); default: on for "
                                                             f"{STOP_PROBE_TASKS}, else off (off under a --budget "
                                                             "unless --sampling boundary)"),
                  hand_motion: bool = typer.Option(True, help="psi reads the hand's and the gripper's change over "
                                                   "the step it predicts instead of the state's last change "
                                                   "(off: 0.13.0's psi)"),
                  ablations: Optional[str] = typer.Option(None, help=ABLATIONS_HELP + " (default all)"),
                  motion_onsets: Optional[bool] = typer.Option(None, help="the outcome loss also learns where "
                                                               "pushing the hand off its path and back succeeds, "
                                                               "not only letting go (default: hammer's on, else off)"),
                  epochs: Optional[int] = EPOCHS_OPTION, hypotheses: Optional[int] = HYPOTHESES_OPTION,
                  restarts: Optional[int] = RESTARTS_OPTION,
                  initial_mode_prior: Optional[float] = typer.Option(
                      None, min=0.0, help="weight of the prior that a state no label reaches is in the first mode "
                      f"(default {STOP_PROBE_RUN.train.weights.initial_mode_prior} with stop probes, else "
                      f"{METAWORLD_RUN.train.weights.initial_mode_prior})"),
                  outcome_weight: Optional[float] = typer.Option(
                      None, min=0.0, help="weight of the outcome loss "
                      f"(default {STOP_PROBE_RUN.train.weights.outcome} with stop probes, else "
                      f"{METAWORLD_RUN.train.weights.outcome})"),
                  budget: Optional[int] = BUDGET_OPTION, sampling: str = SAMPLING_OPTION,
                  sampling_rounds: int = SAMPLING_ROUNDS_OPTION, uncertainty: str = UNCERTAINTY_OPTION,
                  spec: Optional[Path] = SPEC_OPTION,
                  backend: str = BACKEND_OPTION,
                  model: Optional[str] = MODEL_OPTION,
                  base_url: Optional[str] = BASE_URL_OPTION,
                  out: Path = RUN_OUT_OPTION) -> None:
    """Meta-World grounding: demonstrations by Meta-World's expert policies, perturbed replays
    labelled by its success flag, the manipulation training, ablations, mode accuracy against
    the simulator's modes, plots. Needs the 'metaworld' extra."""
    from dataclasses import replace

    from modeground.domains.metaworld.domain import MetaWorldSettings
    from modeground.errors import InputError

    with user_errors():
        if budget is not None and (replays or probe_rounds):
            raise InputError("give either '--budget' or '--replays'/'--probe-rounds'")
        if stop_probes is None and budget is not None and sampling != "boundary":
            stop_probes = False  # a budget's uniform or active rounds have no probes to stop in
        domain = MetaWorldDomain(MetaWorldSettings.for_task(task, motion_onsets, stop_probes))
        config = MetaWorldDomain.run_config(task, seed, domain.config.probes.final_stops)
        rounds = config.probes.rounds if probe_rounds is None else probe_rounds
        if domain.config.probes.final_stops and not rounds and sampling != "boundary":
            raise InputError("stop probes are placed in probe rounds; give '--probe-rounds' or '--budget' with "
                             "'--sampling boundary', or '--no-stop-probes'")
        config = replace(config, replays=replace(config.replays, count=replays or config.replays.count),
                         probes=replace(config.probes, rounds=rounds))
        if not hand_motion:
            config = replace(config, train=replace(config.train, dynamics_controls=()))
        config = finish_run_config(config, domain, seed, ablations=ablations, epochs=epochs, hypotheses=hypotheses,
                                    restarts=restarts, backend=backend, model=model, base_url=base_url,
                                    demos_file=demos_file, spec=spec, workers=workers, demos=demos,
                                    executor=executor, address=address,
                                    budget=budget, sampling=sampling, sampling_rounds=sampling_rounds,
                                    uncertainty=uncertainty, initial_mode_prior=initial_mode_prior,
                                    outcome_weight=outcome_weight)
        results = run_with_progress(domain, config, out)
    print_run(results, out, ("mode_accuracy", "replay_success_fraction"), "mode_accuracy", "_accuracy")
