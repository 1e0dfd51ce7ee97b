"""Counterfactual replays of demonstrations in MuJoCo, labelled by the simulator: the
demonstration's end-effector path followed with one perturbation of
:mod:`modeground.manipulation.paths`, through robosuite's OSC controller.
"""

from __future__ import annotations

import numpy as np

from modeground.domains.robosuite.control import pose_action, quat_to_matrix
from modeground.domains.robosuite.episode import Episode, EpisodeRecorder
from modeground.domains.robosuite.sim import ManipulationSim
from modeground.manipulation.paths import Path, PathTracker, Perturbation, ReplayConfig


def path_of(task, episode: Episode) -> Path:
    """A demonstration's end-effector path (its features' pose, its gripper commands) and
    first MuJoCo state."""
    names = task.feature_names
    pos = episode.features[:, [names.index(f"robot0_eef_pos[{i}]") for i in range(3)]]
    quat = episode.features[:, [names.index(f"robot0_eef_quat[{i}]") for i in range(4)]]
    return Path(pos.astype(np.float64), np.array([quat_to_matrix(q) for q in quat]),
               episode.actions[:, 6].astype(np.float64), episode.states[0])


def replay(sim: ManipulationSim, path: Path, perturbation: Perturbation, config: ReplayConfig) -> Episode:
    """One replay from the path's first state; ``success`` is the simulator's check at the end.

    It ends ``settle_steps`` after the path's end, or as soon as the success check has held
    ``config.success_hold`` steps in a row, as robosuite's demonstration collection ends an
    episode (its ``task_completion_hold_count``). Otherwise a successful replay goes on
    with the task done: to the path's end and its settling (on Square 19 steps in the
    median, up to 188 where the task was done early), steps that a success's feasible
    mode sequence keeps in the final mode. On Square their dynamics (the hand moving on,
    or still, over a placed nut) made the dynamics loss prefer a last mode of their own
    (history/manipulation-measurements.md, "Replays end when the task is done")."""
    sim.reset_to(path.start_state)
    tracker = PathTracker(path, perturbation, config)
    recorder = EpisodeRecorder(sim)
    max_steps = len(path) + config.extra_steps
    hold = config.success_hold or max_steps + 1
    settle = held = 0
    while settle < config.settle_steps and held < hold and len(recorder.rows["actions"]) < max_steps:
        poses = sim.raw_poses()
        target, rot, gripper = tracker.command(poses["eef_pos"])
        recorder.step(pose_action(poses["eef_pos"], quat_to_matrix(poses["eef_quat"]), target, rot, gripper))
        settle += tracker.done
        held = held + 1 if sim.success() else 0
    record = perturbation.to_dict()
    if perturbation.kind == "push+release":
        record.update(push_began=tracker.push_began, toggle_start=tracker.toggle_start)
    return recorder.finish(perturbation=record)
