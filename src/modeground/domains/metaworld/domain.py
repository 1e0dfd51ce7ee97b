"""Meta-World tasks as a :class:`~modeground.domain.Domain` (needs the ``[metaworld]`` extra
when it records or replays).

Records are :class:`~.episode.Episode` lists, kept in HDF5 (:func:`.episode.save_episodes`);
a draw is ``(demonstration index, Perturbation)`` (:mod:`modeground.manipulation.paths`), and a
replay follows the demonstration's hand path with it in this process's environment
(:func:`.rollouts.replay`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from modeground.config import RunConfig
from modeground.domain import Domain, Feature, GroundTruth
from modeground.domains.metaworld.episode import Episode, load_episodes, save_episodes
from modeground.domains.metaworld.rollouts import GRIPPER_TRAVEL_STEPS
from modeground.domains.metaworld.sim import CONTROL_HZ
from modeground.domains.metaworld.tasks import MetaWorldTask, get_task
from modeground.grounding.train import TrainConfig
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
from modeground.manipulation.probes import ProbeConfig, release_probe_draws
from modeground.spec import TaskSpec

TABLE_Z = 0.0  # the table's top in Meta-World's world frame: detour points stay 2 cm above it
# what the robot actuates: psi reads their change (TrainConfig.dynamics_controls). Meta-World's hand
# follows its target smoothly, so "keep moving as before" fits an object at rest and one carried
# alike; on the development seeds 100 and 101 reading the hand's change raised pick-place from
# 0.846 / 0.869 to 0.917 / 0.936 and hammer from 0.926 / 0.704 to 0.984 / 0.988 (docs/metaworld.md)
CONTROLS = ("robot0_eef_pos", "gripper_state")
STOP_PROBE_ROUNDS = 2


def describe(name: str) -> str:
    """What a feature is, in a few words (listed in the LLM prompt)."""
    if name == "robot0_eef_pos":
        return "the hand's position, world frame (m)"
    if name == "gripper_state":
        return "the fingers' opening, 0 (closed) to 1 (open)"
    thing = name.split("_", 1)[0]
    if name.endswith("_to_robot0_eef_pos"):
        return f"the {thing}'s position minus the hand's, world axes (m)"
    return f"the {thing}'s position, world frame (m)"


@dataclass(frozen=True)
class MetaWorldSettings:
    """``task``: a Meta-World task name (:data:`.tasks.TASKS`); ``replay``: how replays are
    perturbed and when they end (the mixture and distances robosuite's replays use);
    ``motion_onsets``: the outcome loss also learns where an impulse (the hand pushed off
    its path and back) succeeds, besides where letting go does (the task's default,
    :meth:`for_task`: on the development seeds 100 and 101 it raised hammer's accuracy from
    0.669 and 0.678 to 0.926 and 0.704, and lowered assembly's from 0.627 and 0.617 to
    0.34 and 0.275); ``probes``: the release probes of a run's probe rounds (robosuite's,
    :mod:`modeground.manipulation.probes`); where they stop around the change into the last
    mode (``final_stops``), the outcome loss learns where a stop succeeds too."""

    task: str = "pick-place-v3"
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    motion_onsets: bool = False
    probes: ProbeConfig = field(default_factory=ProbeConfig)

    def __post_init__(self) -> None:
        get_task(self.task)

    @classmethod
    def for_task(cls, task: str, motion_onsets: bool | None = None, stop_probes: bool | None = None,
                 **fields) -> MetaWorldSettings:
        """The defaults for ``task``: its own ``motion_onsets`` and ``stop_probes`` (the
        probes' ``final_stops``) unless given."""
        known = get_task(task)
        stops = known.stop_probes if stop_probes is None else stop_probes
        return cls(task=task, motion_onsets=known.motion_onsets if motion_onsets is None else motion_onsets,
                   probes=replace(fields.pop("probes", ProbeConfig()), final_stops=stops), **fields)


def metaworld_train_config(stop_probes: bool = False) -> TrainConfig:
    """The manipulation training of the robosuite domain without push releases, psi reading
    the hand's and the gripper's change (``CONTROLS``). With stop probes, the outcome loss
    at weight 3 and no initial-mode prior: on assembly's development data the stops' and
    releases' outcomes placed its aligned and lowered modes at weight 3 and not at 1, and
    the prior pulled the reach mode over the carry (docs/metaworld.md)."""
    config = replace(manipulation_train_config(0), dynamics_controls=CONTROLS)
    if stop_probes:
        config = replace(config, weights=replace(config.weights, outcome=3.0, initial_mode_prior=0.0))
    return config


class MetaWorldDomain(Domain):
    name = "metaworld"
    perturbations = KINDS
    record_suffix = ".hdf5"
    control_hz = CONTROL_HZ
    action_names = ("hand_dx", "hand_dy", "hand_dz", "gripper")
    ablations = ABLATIONS

    def __init__(self, settings: MetaWorldSettings = MetaWorldSettings()):
        self.config = settings
        self.task: MetaWorldTask = get_task(settings.task)
        self.description = self.task.description
        self.features = tuple(Feature(name, describe(name), width) for name, width in self.task.features)
        self._sim = None
        self._paths = None

    def __getstate__(self) -> dict:  # a worker process makes its own environment
        return {**self.__dict__, "_sim": None, "_paths": None}

    @property
    def sim(self):
        if self._sim is None:
            from modeground.domains.metaworld.sim import MetaWorldSim

            self._sim = MetaWorldSim(self.task)
        return self._sim

    @staticmethod
    def run_config(task: str = "pick-place-v3", seed: int = 0, stop_probes: bool | None = None) -> RunConfig:
        """``run metaworld``'s defaults: robosuite's (10 demonstrations, 200 replays in 2
        workers, every ablation) and the training of :func:`metaworld_train_config`; with stop
        probes (the task's default unless given), ``STOP_PROBE_ROUNDS`` probe rounds."""
        stops = get_task(task).stop_probes if stop_probes is None else stop_probes
        return RunConfig(seed=seed, demos=10, replays=replace(RunConfig().replays, count=200), workers=2,
                         train=replace(metaworld_train_config(stops), seed=seed), ablations=ABLATIONS,
                         probes=replace(RunConfig().probes, rounds=STOP_PROBE_ROUNDS if stops else 0))

    def settings(self) -> dict:
        return asdict(self.config)

    def train_config(self) -> TrainConfig:
        """:func:`metaworld_train_config` for this domain's probes."""
        return metaworld_train_config(self.config.probes.final_stops)

    # --- demonstrations -----------------------------------------------------------------

    def demonstrations(self, count: int, seed: int, max_tries: int = 3) -> list[Episode]:
        """``count`` successful expert demonstrations, from attempts 0, 1, ... (the placement
        and noise of attempt ``a`` come from ``seed * 100_000 + a``)."""
        from modeground.domains.metaworld.rollouts import expert_demo

        def attempt(a: int) -> Episode:
            episode = expert_demo(self.sim, seed * 100_000 + a)
            episode.attrs["attempt"] = a
            return episode

        return successful_demonstrations(attempt, count, f"Meta-World's {self.task.name} expert", max_tries)

    def load_demonstrations(self, path: Path) -> list[Episode]:
        """A file of episodes as this domain saves them (a run's ``demos.hdf5``)."""
        return require_successful(self.load_records(path), path)

    # --- replays ------------------------------------------------------------------------

    def paths(self, demos: list[Episode]):
        """The demonstrations' hand paths (kept for the last demonstrations asked)."""
        from modeground.domains.metaworld.rollouts import path_of

        if self._paths is None or self._paths[0] is not demos:  # held, so no other list can take its id
            self._paths = (demos, [path_of(self.task, d) for d in demos])
        return self._paths[1]

    def draw_replays(self, demos, count: int, rng: np.random.Generator) -> list:
        return plan_replays(self.paths(demos), count, TABLE_Z, self.config.replay, rng)

    def uncertain_replays(self, uncertainty, spec: TaskSpec, demos):
        """Uniform replays drawn ``UNCERTAIN_POOL`` times over, of which those acting where
        the grounding is least sure of the demonstrations' modes are kept
        (:func:`~modeground.manipulation.grounding.aim_by_uncertainty`)."""
        return aim_by_uncertainty(self.paths(demos), self.trajectories(demos), uncertainty, TABLE_Z,
                                  self.config.replay)

    def probes(self, predict, spec: TaskSpec, demos):
        """Releases around each mode change of the grounding's segmentation of the
        demonstrations inside a hold (:func:`~modeground.manipulation.probes.release_probe_draws`),
        counted from the Sawyer's closing time."""
        return release_probe_draws(self.paths(demos), predict(self.trajectories(demos).states), self.config.probes,
                                   self.config.replay.gripper_steps,
                                   lambda count, rng: self.draw_replays(demos, count, rng),
                                   GRIPPER_TRAVEL_STEPS)

    def replay(self, demos, draws) -> list[Episode]:
        from modeground.domains.metaworld.rollouts import replay

        paths = self.paths(demos)
        return [replay(self.sim, paths[d], p, self.config.replay) for d, p in draws]

    def trajectories(self, records: list[Episode]):
        """Padded by each last row; a gripper release's onset recorded for the outcome loss,
        counted once the Sawyer's fingers have had time to close (``GRIPPER_TRAVEL_STEPS``),
        and an impulse's where ``motion_onsets``."""
        return trajectory_set(self.task.feature_names, records, GRIPPER_TRAVEL_STEPS, self.config.motion_onsets,
                              self.config.probes.final_stops)

    def actions(self, records: list[Episode]) -> np.ndarray:
        return padded_actions(records)

    def save_records(self, records: list[Episode], path: Path) -> None:
        save_episodes(path, self.task.name, records)

    def load_records(self, path: Path) -> list[Episode]:
        return load_episodes(path, self.task.name, len(self.feature_names))

    # --- evaluation ---------------------------------------------------------------------

    def ground_truth(self) -> MetaWorldGroundTruth:
        return MetaWorldGroundTruth(self.task.num_modes)

    def extra_results(self, run) -> dict:
        attempts = [d.attrs.get("attempt") for d in run.demos]  # none in demonstrations read from a file
        return {"task": self.task.name, "demo_attempts": None if None in attempts else max(attempts) + 1}


class MetaWorldGroundTruth(GroundTruth):
    """The rules of :mod:`.modes`, from the events each episode recorded in the simulator."""

    def __init__(self, num_modes: int):
        self.num_modes = num_modes

    def modes(self, records: list[Episode]) -> np.ndarray:
        modes = np.full((len(records), max(len(e) for e in records)), -1, dtype=np.int64)
        for i, episode in enumerate(records):
            modes[i, :len(episode)] = episode.true_modes()
        return modes
