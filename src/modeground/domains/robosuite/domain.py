"""robosuite Lift, Can and Square as a :class:`~modeground.domain.Domain` (needs the
``[robosuite]`` extra when it records or replays).

Records are simulated :class:`~.episode.Episode` lists, kept in robomimic-layout HDF5;
a draw is ``(demonstration index, Perturbation)`` and a replay follows the
demonstration's end-effector path with that perturbation in this process's simulator
(:func:`.replay.replay`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from modeground.config import RunConfig
from modeground.domain import Domain, Feature, GroundTruth
from modeground.domains.robosuite.cameras import OBSERVATIONS, SceneCamera
from modeground.domains.robosuite.dataset import episode_to_trajectory, load_episodes, true_modes
from modeground.domains.robosuite.episode import Episode
from modeground.domains.robosuite.policies import PolicySettings
from modeground.domains.robosuite.replay import path_of
from modeground.domains.robosuite.replay import replay as replay_one
from modeground.domains.robosuite.sim import CONTROL_FREQ
from modeground.domains.robosuite.tasks import ManipulationTask, get_task
from modeground.errors import InputError
from modeground.grounding.train import TrainConfig
from modeground.grounding.vision import check_image_size
from modeground.manipulation.grounding import (
    ABLATIONS,
    aim_by_uncertainty,
    manipulation_train_config,
    padded_actions,
    require_successful,
    successful_demonstrations,
    trajectory_set,
)
from modeground.manipulation.paths import KINDS, ReplayConfig, plan_replays
from modeground.manipulation.paths import Path as ReplayPath
from modeground.manipulation.probes import ProbeConfig, plan_push_releases, release_probe_draws
from modeground.spec import TaskSpec


def describe(name: str, task: ManipulationTask) -> str:
    """What a feature of ``task`` is, in a few words (listed in the LLM prompt)."""
    if name == "robot0_eef_pos":
        return "the end effector's position, world frame (m)"
    if name == "robot0_eef_quat":
        return "the end effector's orientation, quaternion (x, y, z, w)"
    if name == "gripper_state":
        return "the finger opening (m), about 0.08 when open"
    thing = name.split("_", 1)[0]
    if name.endswith("_to_robot0_eef_pos"):
        return f"the {thing}'s position minus the end effector's, world axes (m)"
    if name.endswith("_to_robot0_eef_quat"):
        return f"the {thing}'s orientation relative to the end effector"
    if name.endswith("_quat"):
        return f"the {thing}'s orientation, quaternion (x, y, z, w)"
    return f"the {thing}'s position, world frame (m)"


@dataclass(frozen=True)
class RobosuiteSettings:
    """``task``: lift, can or square; ``replay``: how replays are perturbed and when they
    end; ``probes``: push releases and release probes (beyond the paper); ``policies``:
    also evaluate BC and GLiDE+BC (Table 3) with ``policy``; ``observations``: what the
    grounding classifier reads, the features (``state``) or camera images or the object's
    mask with proprioception (:mod:`.cameras`), ``image_size`` pixels square, rendered in
    ``render_workers`` processes."""

    task: str = "lift"
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    probes: ProbeConfig = field(default_factory=ProbeConfig)
    policies: bool = False
    policy: PolicySettings = field(default_factory=PolicySettings)
    observations: str = "state"
    image_size: int = 84
    render_workers: int = 2

    def __post_init__(self) -> None:
        if self.observations not in OBSERVATIONS:
            raise InputError(f"option '--observations' is {self.observations!r}; expected one of "
                             f"{', '.join(OBSERVATIONS)}")
        check_image_size(self.image_size)
        if self.policies and self.observations != "state":
            raise InputError("option '--policies' needs '--observations state': the policies' mode monitor reads "
                             "a state classifier at run time")

    @classmethod
    def for_task(cls, task: str, push_releases: int | None = None, **fields) -> RobosuiteSettings:
        """The defaults for ``task``: its own push releases (``ManipulationTask.push_releases``)
        unless ``push_releases`` is given (``probes``' other settings are kept)."""
        push = get_task(task).push_releases if push_releases is None else push_releases
        return cls(task=task, probes=replace(fields.pop("probes", ProbeConfig()), push_releases=push), **fields)


class RobosuiteDomain(Domain):
    name = "robosuite"
    perturbations = KINDS
    record_suffix = ".hdf5"
    control_hz = CONTROL_FREQ
    action_names = ("eef_dx", "eef_dy", "eef_dz", "eef_dax", "eef_day", "eef_daz", "gripper")
    ablations = ABLATIONS
    evaluation_settings = ("policies", "policy")

    def __init__(self, settings: RobosuiteSettings = RobosuiteSettings()):
        self.config = settings
        self.task = get_task(settings.task)
        self.description = self.task.description
        self.features = tuple(Feature(name, describe(name, self.task), width) for name, width in self.task.features)
        self._sim = None
        self._paths: tuple[list[Episode], list[ReplayPath]] | None = None
        self._camera: SceneCamera | None = None

    def __getstate__(self) -> dict:  # a worker process makes its own simulator, and replays see no camera
        return {**self.__dict__, "_sim": None, "_paths": None, "_camera": None}

    @property
    def sim(self):
        if self._sim is None:
            from modeground.domains.robosuite.sim import ManipulationSim

            self._sim = ManipulationSim(self.task)
        return self._sim

    @staticmethod
    def run_config(task: str, seed: int = 0, push_releases: int | None = None,
                   observations: str = "state", image_encoder: str | None = None) -> RunConfig:
        """``run robosuite``'s defaults for ``task``: 10 demonstrations, 200 replays in 2
        workers, every ablation, and the training that goes with the task's push releases.
        On images or masks the ablations are k-means alone, beside the state classifier
        on the same replays (each CNN ablation would cost a CNN's training), and the
        encoder is ``image_encoder``: ``keypoints`` (the default) pretrains and freezes it,
        and the heads train on the state schedule (2 x 200 epochs; Lift development seed
        0: mode accuracy 0.923, against 0.820 at the schedule below and 0.472 end to end;
        on the record seeds images were no better, Can 0's mask was: docs/pixels.md);
        ``end-to-end`` (the paper's CNN) trains half the epochs (race and annealing halved
        too) in one restart, since on the state schedule it would take 55 minutes on Lift's
        13,600 distinct images (2 cores: 8 s an epoch; chosen for the time)."""
        push = get_task(task).push_releases if push_releases is None else push_releases
        train = replace(manipulation_train_config(push), seed=seed)
        if observations != "state":
            train = replace(train, image_encoder=image_encoder or "keypoints")
            if train.image_encoder == "end-to-end":
                train = replace(train, epochs=100, race_epochs=15, anneal_epochs=15, restarts=1)
        return RunConfig(seed=seed, demos=10, replays=replace(RunConfig().replays, count=200), workers=2,
                         train=train, ablations=ABLATIONS if observations == "state" else ("kmeans",))

    def settings(self) -> dict:
        return asdict(self.config)

    def train_config(self) -> TrainConfig:
        return manipulation_train_config(self.config.probes.push_releases)

    def camera(self) -> SceneCamera | None:
        """The cameras of ``observations`` image or mask (None for states); they see the
        records this domain has laid out (:meth:`trajectories`)."""
        if self.config.observations == "state":
            return None
        if self._camera is None:
            self._camera = SceneCamera(self.task, self.feature_names, self.config.observations,
                                       self.config.image_size, self.config.render_workers, self.sim.model_xml)
        return self._camera

    # --- demonstrations -----------------------------------------------------------------

    def demonstrations(self, count: int, seed: int, max_tries: int = 3) -> list[Episode]:
        """``count`` successful scripted demonstrations, from attempts 0, 1, ... (:meth:`scripted_attempt`)."""
        return successful_demonstrations(lambda attempt: self.scripted_attempt(seed, attempt), count,
                                         f"the scripted {self.task.name} demonstrator", max_tries)

    def scripted_attempt(self, seed: int, attempt: int) -> Episode:
        """The scripted demonstrator's attempt ``attempt`` (objects placed from seed
        ``seed * 100_000 + attempt``), successful or not, the attempt kept in its attrs."""
        from modeground.domains.robosuite.scripted import scripted_demo

        episode = scripted_demo(self.sim, seed * 100_000 + attempt)
        episode.attrs["attempt"] = attempt
        return episode

    def load_demonstrations(self, path: Path) -> list[Episode]:
        """A robomimic low-dim file (ours, or robomimic's own: features are then recomputed
        from its MuJoCo states)."""
        return require_successful(load_episodes(self.task, path, self.sim), path)

    # --- replays ------------------------------------------------------------------------

    def paths(self, demos: list[Episode]) -> list[ReplayPath]:
        """The demonstrations' end-effector paths (kept for the last demonstrations asked)."""
        if self._paths is None or self._paths[0] is not demos:  # held, so no other list can take its id
            self._paths = (demos, [path_of(self.task, d) for d in demos])
        return self._paths[1]

    def draw_replays(self, demos, count: int, rng: np.random.Generator) -> list:
        return plan_replays(self.paths(demos), count, self.sim.scene.table_z, self.config.replay, rng)

    def aimed_replays(self, demos, seed: int, limit: int | None = None) -> dict[str, list]:
        """Push releases at the end of each hold: ``probes.push_releases`` per demonstration,
        or as many fewer as keep them within ``limit``."""
        per_demo = self.config.probes.push_releases
        if limit is not None:
            per_demo = min(per_demo, limit // max(1, len(demos)))
        if not per_demo:
            return {}
        return {"push_release": plan_push_releases(self.paths(demos), replace(self.config.probes,
                                                   push_releases=per_demo), self.config.replay, seed=(seed, 0))}

    def uncertain_replays(self, uncertainty, spec: TaskSpec, demos):
        """Uniform replays drawn ``UNCERTAIN_POOL`` times over, of which those acting where
        the grounding is least sure of the demonstrations' modes are kept
        (:func:`~modeground.manipulation.grounding.aim_by_uncertainty`)."""
        return aim_by_uncertainty(self.paths(demos), self.trajectories(demos), uncertainty, self.sim.scene.table_z,
                                  self.config.replay)

    def probes(self, predict, spec: TaskSpec, demos):
        """Releases around each mode change of the grounding's segmentation of the demonstrations
        (:func:`~modeground.manipulation.probes.release_probe_draws`)."""
        return release_probe_draws(self.paths(demos), predict(self.trajectories(demos).states), self.config.probes,
                                   self.config.replay.gripper_steps,
                                   lambda count, rng: self.draw_replays(demos, count, rng))

    def replay(self, demos, draws) -> list[Episode]:
        paths = self.paths(demos)
        return [replay_one(self.sim, paths[d], p, self.config.replay) for d, p in draws]

    def trajectories(self, records: list[Episode]):
        """The records as a trajectory set; the camera, where there is one, keeps their MuJoCo states."""
        camera = self.camera()
        for record in records if camera is not None else ():
            camera.register(record.features, record.states)
        return trajectory_set(self.task.feature_names, records)

    def actions(self, records: list[Episode]) -> np.ndarray:
        return padded_actions(records)

    def save_records(self, records: list[Episode], path: Path) -> None:
        from modeground.domains.robosuite.robomimic import write_trajectories

        model = self.sim.model_xml()
        write_trajectories(path, [episode_to_trajectory(self.task, e, model) for e in records], self.sim.env_args())

    def load_records(self, path: Path) -> list[Episode]:
        return load_episodes(self.task, path)

    # --- evaluation ---------------------------------------------------------------------

    def ground_truth(self) -> RobosuiteGroundTruth:
        return RobosuiteGroundTruth(self)

    def extra_results(self, run) -> dict:
        attempts = [d.attrs.get("attempt") for d in run.demos]  # none in demonstrations read from a file
        extra = {"task": self.task.name, "demo_attempts": None if None in attempts else max(attempts) + 1,
                 "observations": self.config.observations}
        if self._camera is not None and self._camera.rendered:  # none where every image was in a frame file
            extra.update(rendered_images=self._camera.rendered, render_seconds=self._camera.seconds,
                         render_seconds_per_1000=1000 * self._camera.seconds / self._camera.rendered)
        if self.config.policies:
            from modeground.domains.robosuite.policies import evaluate_policies

            extra["policies"] = evaluate_policies(self, run, self.config.policy)
        return extra


class RobosuiteGroundTruth(GroundTruth):
    """The paper's appendix rules (:mod:`.modes`), from contacts and object poses."""

    def __init__(self, domain: RobosuiteDomain):
        self.domain, self.num_modes = domain, domain.task.num_modes

    def modes(self, records: list[Episode]) -> np.ndarray:
        return true_modes(self.domain.task, self.domain.sim.scene, records)
