"""2D polygon navigation as a :class:`~modeground.domain.Domain`.

A replay is kinematic: the perturbed state sequence is the replay, and the task's oracle
labels it, so drawing a perturbation means drawing the whole perturbed path
(:mod:`.perturb`) and replaying a batch of them is one vectorised oracle call.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from modeground.config import ProbeRounds, ReplayBudget, RunConfig
from modeground.data import TrajectorySet
from modeground.domain import Feature, GroundTruth, TrajectoryDomain
from modeground.domains.nav.demos import scripted_demos
from modeground.domains.nav.evaluation import mode_miou
from modeground.domains.nav.perturb import KINDS, BoundaryProbes, perturb_detour, perturb_impulse, perturb_probe
from modeground.domains.nav.policies import PolicyEvalConfig
from modeground.domains.nav.probes import boundary_points, boundary_sides, uncertain_points
from modeground.domains.nav.render import TopDownCamera
from modeground.domains.nav.task import PolygonTask
from modeground.errors import InputError
from modeground.grounding.train import TrainConfig, with_failure_loss
from modeground.grounding.vision import check_image_size
from modeground.metrics import mode_overlap
from modeground.spec import TaskSpec

FEATURES = (Feature("x", "the point robot's horizontal position"),
            Feature("y", "the point robot's vertical position"))


def nav_train_config() -> TrainConfig:
    """The training defaults of ``run nav``, for its 4000 replays (history/nav-measurements.md, "Training, as
    measured"): 2400 updates in 60 epochs of 40 batches (``TrainConfig`` has 6000 for
    1000 trajectories; the boundary probes that follow decide most boundaries, but after 40
    epochs a spill of the goal can outlast them), its race of 400 updates, the success-weight
    ramp over 800, and L_fail in log space at weight 0.5 (``TrainConfig`` keeps the paper's
    L_fail at weight 1). Smaller sets (``--budget``, images, probe rounds that retrain) keep
    those 2400 updates (``min_updates``): on 5-mode development seeds 10-15 at 1000 oracle
    calls with boundary rounds, the median mIoU rose from 0.700 to 0.919 at the default
    restarts and hypotheses (docs/label-efficiency.md). A CNN races at half its epochs
    (``image_race_epochs``, :func:`~modeground.grounding.fit.training_with_camera`) where
    it is trained end to end; by default its encoder is a frozen keypoint autoencoder
    (``image_encoder``, :mod:`~modeground.grounding.keypoints`): on the 5-mode development
    seed 10's 2000 replays, mIoU 0.811 against 0.584 end to end, in a third of the time.
    It keeps 8 keypoints: 2 (``frozen_keypoints``) raised the 5-mode development seeds 12,
    13 and 15 from 0.830, 0.190 and 0.723 to 0.927, 0.825 and 0.814, but lowered the record
    seeds' median mIoU from 0.804 to 0.712 on 5 modes, and 4-mode seeds 0-2 from 0.891,
    0.905 and 0.891 to 0.733, 0.725 and 0.817 (docs/pixels.md). The CNN's heads train 4
    times on the one frozen encoder, the lowest final loss kept (``image_restarts``): on the
    5-mode development seeds 12-15 the median mIoU rose from 0.777 to 0.798; on the record
    seeds the lowest 5-mode run rose from 0.303 to 0.709 and no median fell (docs/pixels.md).
    The encoder reads the image less the still table (``image_background``) and the heads
    its keypoints' 2 principal components (``keypoint_components``): the table's colours
    no longer move the keypoints near polygon edges, and the heads see one position, not 8
    near copies of it; on the 5-mode development seeds 12-15 the median mIoU rose from
    0.798 to 0.881, where either change alone left it at 0.798 or collapsed (docs/pixels.md)."""
    return with_failure_loss(TrainConfig(epochs=60, race_epochs=10, anneal_epochs=20, warmup_epochs=5,
                                         min_updates=2400, image_race_epochs=30, image_encoder="keypoints",
                                         image_restarts=4, image_background=True, keypoint_components=2), "log")


OBSERVATIONS = ("state", "image")


@dataclass(frozen=True)
class NavSettings:
    """``perturbation``: the replays' kind (detour, impulse or mixed); ``observations``:
    what the grounding classifier reads, the (x, y) state or its top-down image of
    ``image_size`` pixels square (:class:`~.render.TopDownCamera`); ``policies``: also
    evaluate BC, GLiDE+BC and GLiDE+Planning (Table 1) with ``policy``."""

    perturbation: str = "detour"
    observations: str = "state"
    image_size: int = 64
    policies: bool = False
    policy: PolicyEvalConfig = field(default_factory=PolicyEvalConfig)

    def __post_init__(self) -> None:
        if self.perturbation not in KINDS:
            raise InputError(f"option '--perturbation' is {self.perturbation!r}; expected one of {', '.join(KINDS)}")
        if self.observations not in OBSERVATIONS:
            raise InputError(f"option '--observations' is {self.observations!r}; expected one of "
                             f"{', '.join(OBSERVATIONS)}")
        check_image_size(self.image_size)
        if self.policies and self.observations == "image":
            raise InputError("option '--policies' needs '--observations state': the 2D policies read the state "
                             "classifier")


class NavDomain(TrajectoryDomain):
    name = "nav"
    features = FEATURES
    perturbations = KINDS
    evaluation_settings = ("policies", "policy")
    foresees_replays = True
    action_names = ("dx", "dy")

    def __init__(self, task: PolygonTask, settings: NavSettings = NavSettings()):
        self.task, self.config = task, settings
        self.description = task.description()
        self._camera: TopDownCamera | None = None

    @staticmethod
    def run_config(seed: int = 0, observations: str = "state") -> RunConfig:
        """``run nav``'s defaults: 6 demonstrations, 2000 successful and 2000 failing replays
        (trained on without the demonstrations), 250 + 250 held out, and two rounds of
        boundary probes (as many again each), each followed by fine-tuning (beyond the
        paper; history/nav-measurements.md, "Measured"). On images, 1000 + 1000 replays in
        one round (the paper's real-robot budget of 2000 labelled trajectories; on
        development seeds 10-12 the state classifier did about as well as with 500 + 500 and
        a probe round of 500 + 500: docs/pixels.md)."""
        budget = ReplayBudget(successes=2000, failures=2000)
        rounds = 2
        if observations == "image":
            budget, rounds = ReplayBudget(successes=1000, failures=1000), 0
        return RunConfig(seed=seed, demos=6, train_on_demos=False, replays=budget,
                         test=ReplayBudget(successes=250, failures=250),
                         probes=ProbeRounds(rounds=rounds, training="fine_tune", budget=budget),
                         train=replace(nav_train_config(), seed=seed))

    def settings(self) -> dict:
        return {"task": self.task.to_dict(), **asdict(self.config)}

    def train_config(self) -> TrainConfig:
        return nav_train_config()

    def camera(self) -> TopDownCamera | None:
        if self.config.observations != "image":
            return None
        if self._camera is None:
            self._camera = TopDownCamera(self.task, self.config.image_size)
        return self._camera

    def save_task(self, out: Path) -> None:
        self.task.save(out / "task.json")

    # --- demonstrations -----------------------------------------------------------------

    def demonstrations(self, count: int, seed: int) -> TrajectorySet:
        return scripted_demos(self.task, count, seed=seed)

    def load_demonstrations(self, path: Path) -> TrajectorySet:
        demos = TrajectorySet.load(path)
        if demos.states.shape[2] != 2:
            raise InputError(f"field 'states' has shape {demos.states.shape}; a 2D task's states are (N, T, 2) "
                             "positions (x, y)", str(path))
        if not demos.success.all():
            raise InputError(f"field 'success' marks {int((~demos.success).sum())} trajectories failed; "
                             "demonstrations must all succeed", str(path))
        if not self.task.success(demos.states, demos.lengths).all():
            bad = int(np.flatnonzero(~self.task.success(demos.states, demos.lengths))[0])
            raise InputError(f"trajectory {bad} does not solve this task (the oracle says it fails)", str(path))
        return TrajectorySet(demos.states, demos.success, demos.lengths, ("x", "y"))

    def actions(self, records: TrajectorySet) -> np.ndarray:
        """The displacement each step made (``s_{t+1} - s_t``; the 2D policies' action), zero
        at each last step."""
        actions = np.zeros_like(records.states)
        actions[:, :-1] = records.states[:, 1:] - records.states[:, :-1]
        actions[~records.mask] = 0.0
        actions[np.arange(len(records)), records.lengths - 1] = 0.0
        return actions

    # --- replays ------------------------------------------------------------------------

    def draw_replays(self, demos: TrajectorySet, count: int, rng: np.random.Generator) -> np.ndarray:
        """``(count, T, 2)`` perturbed paths of the configured kind."""
        bounds, states = self.task.bounds, demos.states
        if self.config.perturbation == "mixed":
            half = count // 2
            return np.concatenate([perturb_detour(states, rng, half, bounds),
                                   perturb_impulse(states, rng, count - half, bounds)])
        perturb = perturb_detour if self.config.perturbation == "detour" else perturb_impulse
        return perturb(states, rng, count, bounds)

    def probes(self, predict, spec: TaskSpec, demos: TrajectorySet):
        """Jumps to the grounding's boundaries on the evaluation grid and back
        (:func:`~.perturb.perturb_probe`)."""
        xs, ys, grid = self.task.grid()
        predicted = predict(grid).reshape(len(ys), len(xs))
        aims = BoundaryProbes(boundary_points(predicted, grid), boundary_sides(predicted), predict(demos.states),
                              spec.feasibility_matrix())
        return lambda count, rng: perturb_probe(demos.states, rng, count, self.task.bounds, aims)

    def foresee(self, demos: TrajectorySet, draws: np.ndarray) -> TrajectorySet:
        """A drawn path is the replay's states."""
        return TrajectorySet(draws, np.zeros(len(draws), bool), feature_names=demos.feature_names)

    def uncertain_replays(self, uncertainty, spec: TaskSpec, demos: TrajectorySet):
        """Detours whose Z is a grid point drawn in proportion to the grounding's
        uncertainty there (:func:`~.probes.uncertain_points`)."""
        xs, ys, grid = self.task.grid()
        weights, spacing = uncertainty(grid), np.array([xs[1] - xs[0], ys[1] - ys[0]])
        bounds = self.task.bounds
        return lambda count, rng: perturb_detour(demos.states, rng, count, bounds, np.clip(
            uncertain_points(grid, weights, rng, count, spacing), bounds[:, 0], bounds[:, 1]))

    def replay(self, demos: TrajectorySet, draws: np.ndarray) -> TrajectorySet:
        return TrajectorySet(draws, self.task.success(draws), feature_names=demos.feature_names)

    # --- evaluation ---------------------------------------------------------------------

    def ground_truth(self) -> NavGroundTruth:
        return NavGroundTruth(self.task)

    def extra_results(self, run) -> dict:
        extra = {"modes": self.task.num_modes, "demo_segmentation_accuracy": run.results["mode_accuracy"],
                 "augment_seconds": sum(run.log.get(stage) or 0.0 for stage in ("demos", "replays", "test"))}
        if self.config.policies:
            from modeground.domains.nav.policies import evaluate_and_plot_policies

            progress = (lambda name: run.progress(name, 0, 1)) if run.progress else None
            extra["policies"] = evaluate_and_plot_policies(self.task, run.grounding.model, run.spec, run.demos,
                                                           self.config.policy, run.config.seed, run.out, progress)
        return extra


class NavGroundTruth(GroundTruth):
    """A state's true mode is the first polygon that covers it, else free space; a
    grounding is scored on the evaluation grid by overlap and mIoU."""

    def __init__(self, task: PolygonTask):
        self.task, self.num_modes = task, task.num_modes

    def modes(self, records: TrajectorySet) -> np.ndarray:
        return np.where(records.mask, self.task.true_modes(records.states), -1)

    def metrics(self, predict) -> dict[str, float]:
        _, _, grid = self.task.grid()
        predicted, truth = predict(grid), self.task.true_modes(grid)
        return {"mode_overlap": mode_overlap(predicted, truth),
                "mode_miou": mode_miou(predicted, truth, self.num_modes)}

    def uncertainty_maps(self, uncertainty) -> dict[str, np.ndarray]:
        """``grid_entropy: (R*R,)`` over the evaluation grid (row-major in y)."""
        return {"grid_entropy": uncertainty(self.task.grid()[2])}

    def plots(self, out: Path, demos: TrajectorySet, predictions, metrics, replays: TrajectorySet,
              maps: dict[str, np.ndarray] | None = None) -> None:
        from modeground.domains.nav import plots

        _, _, grid = self.task.grid()
        found = {name: (predict(grid), metrics[name]["mode_overlap"]) for name, predict in predictions.items()}
        plots.plot_task(self.task, demos.states, out / "task.png")
        plots.plot_replays(self.task, replays.states, replays.success, out / "replays.png")
        plots.plot_mode_map(self.task, found["GLiDE"][0], out / "mode_map.png", metrics["GLiDE"]["mode_overlap"],
                            metrics["GLiDE"]["mode_miou"], entropy=(maps or {}).get("grid_entropy"))
        if len(found) > 1:
            plots.plot_mode_maps(self.task, found, out / "ablations.png")


@dataclass
class AugmentReport:
    raw_success_fraction: float
    generated: int


def augment(task: PolygonTask, demos: TrajectorySet, n_success: int, n_fail: int, seed: int,
            kind: str = "detour", batch: int = 2000) -> tuple[TrajectorySet, AugmentReport]:
    """``n_success`` successful and ``n_fail`` failing perturbed replays of ``demos`` (of
    ``kind``), labelled by the task's oracle: the first round of ``run nav``, alone."""
    from modeground.execute import Executor
    from modeground.run import collect_balanced

    domain = NavDomain(task, NavSettings(perturbation=kind))
    data, tried, succeeded = collect_balanced(
        domain, demos, lambda n, rng: domain.draw_replays(demos, n, rng),
        ReplayBudget(successes=n_success, failures=n_fail, batch=batch), np.random.default_rng(seed), Executor())
    return data, AugmentReport(raw_success_fraction=succeeded / tried, generated=tried)
