"""Demonstrations by Meta-World's expert policies, and counterfactual replays of them.

A demonstration is the expert acting from a random placement, with Gaussian noise on its
hand motion (``ACTION_NOISE``), kept only when it succeeds. It ends once success has held
``SUCCESS_HOLD`` steps, as robosuite's demonstration collection ends an episode (its
``task_completion_hold_count``), or after ``MAX_STEPS``.

A replay follows a demonstration's hand path with one perturbation, with the tracker
and perturbations arm domains share (:mod:`modeground.manipulation.paths`), moving
the hand toward the path point ``lookahead`` steps ahead with ``TRACK_GAIN``, which
keeps a replay at the demonstration's pace (a plain replay is 3-7 % longer than its
demonstration; the experts' own gain, 10, made them 20-30 % longer, and assembly's
replays then closed the gripper above the handle). The path's gripper command is the
expert's grip where it grips (0.6-1; closing at 1 instead squeezed assembly's handle out
of every plain replay) and -1 (open) elsewhere, so the tracker's toggle, its negation,
opens a closed gripper and closes an open one.
"""

from __future__ import annotations

import numpy as np

from modeground.domains.metaworld.episode import Episode, EpisodeRecorder
from modeground.manipulation.paths import Path, PathTracker, Perturbation, ReplayConfig

ACTION_NOISE = 0.1  # std of the noise on the expert's hand motion, in action units (1 = 1 cm per step)
SUCCESS_HOLD = 10
MAX_STEPS = 500     # Meta-World's own horizon
# the Sawyer's fingers stop closing 14-20 steps after the close command (5 expert demonstrations
# of each task): a toggle counts as letting go of the object only after that long closed
GRIPPER_TRAVEL_STEPS = 20
TRACK_GAIN = 33.0   # 1 / (lookahead 3 x 1 cm per action unit): full speed at a point 3 cm ahead


def expert_demo(sim, seed: int, noise: float = ACTION_NOISE) -> Episode:
    """The expert's episode from the placement of ``seed`` (noise drawn from ``seed`` too),
    successful or not."""
    rng = np.random.default_rng(seed)
    placement = sim.place(seed)
    recorder, held = EpisodeRecorder(sim, placement), 0
    while held < SUCCESS_HOLD and len(recorder) < MAX_STEPS:
        action = sim.expert_action()
        action[:3] = np.clip(action[:3] + rng.normal(0.0, noise, 3), -1.0, 1.0)
        recorder.step(action)
        held = held + 1 if sim.success else 0
    return recorder.finish(seed=seed)


def path_of(task, episode: Episode) -> Path:
    """A demonstration's hand path: positions, gripper commands (the expert's grip, -1
    where it does not grip) and its placement (rotations are the identity: Meta-World's
    hand does not turn)."""
    names = task.feature_names
    pos = episode.features[:, [names.index(f"robot0_eef_pos[{i}]") for i in range(3)]].astype(np.float64)
    grip = episode.actions[:, 3].astype(np.float64)
    gripper = np.where(grip > 0, grip, -1.0)
    return Path(pos, np.broadcast_to(np.eye(3), (len(pos), 3, 3)), gripper, episode.placement)


def replay(sim, path: Path, perturbation: Perturbation, config: ReplayConfig) -> Episode:
    """One replay from the path's placement; ``success`` is Meta-World's at the end. It
    ends ``config.settle_steps`` after the path's end, once success has held
    ``config.success_hold`` steps, or ``config.extra_steps`` past the path's length."""
    sim.reset(path.start_state)
    tracker = PathTracker(path, perturbation, config)
    recorder = EpisodeRecorder(sim, path.start_state)
    max_steps = len(path) + config.extra_steps
    hold = config.success_hold or max_steps + 1
    settle = held = 0
    while settle < config.settle_steps and held < hold and len(recorder) < max_steps:
        target, _, gripper = tracker.command(sim.hand())
        recorder.step(sim.move_action(target, gripper, TRACK_GAIN))
        settle += tracker.done
        held = held + 1 if sim.success else 0
    # where the hand left the path, and where a push+release's toggle began (at the push's peak)
    return recorder.finish(perturbation=perturbation.to_dict() | {"push_began": tracker.push_began,
                                                                   "toggle_start": tracker.toggle_start})
