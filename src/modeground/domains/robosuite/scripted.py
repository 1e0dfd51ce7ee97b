"""Scripted demonstrators: waypoints through each task, with natural variation.

A script is a list of :class:`Phase`; each phase computes its target pose from the
current scene (so it follows where the objects really are) and ends when the end
effector is there, or after a fixed number of steps.  Heights, grasp offsets, speeds and
pauses are drawn per demonstration, so no two demonstrations are alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from modeground.domains.robosuite.control import CLOSED, OPEN, pose_action, quat_to_matrix, rotation_vector, top_down
from modeground.domains.robosuite.episode import Episode, EpisodeRecorder
from modeground.domains.robosuite.sim import ManipulationSim

GRIPPER_STEPS = 12  # the gripper command moves 0.2 per step: about 10 steps to open or close
# A move has arrived when it is within tolerance, or when it stops getting closer: the OSC
# controller settles a centimetre or two short under a held object's weight or a contact,
# and pushing on would only make the demonstration hover there.
STALL_STEPS = 5
STALL_PROGRESS = (0.001, 0.01)  # metres and radians gained over the last STALL_STEPS steps


@dataclass
class Phase:
    """``target(poses) -> (pos (3,), rot (3, 3))``, where ``poses`` are the current raw poses
    plus ``start``, those when the phase began; done within ``tolerance`` metres or once
    the end effector stops closing in (see STALL_STEPS), after ``steps`` steps when given,
    and in any case after ``limit`` steps."""

    name: str
    target: Callable[[dict], tuple[np.ndarray, np.ndarray]]
    gripper: float
    tolerance: float = 0.01
    steps: int | None = None
    speed: float = 0.6
    limit: int = 80


def yaw_of(quat: np.ndarray) -> float:
    m = quat_to_matrix(quat)
    return float(np.arctan2(m[1, 0], m[0, 0]))


def nearest_yaw(yaw: float, symmetry: float, reference: float = np.pi / 2) -> float:
    """The angle ``yaw + k * symmetry`` closest to ``reference`` (the arm's resting yaw)."""
    return reference + (yaw - reference + symmetry / 2) % symmetry - symmetry / 2


def _grasp_phases(rng, grasp_point, yaw, lift_to) -> list[Phase]:
    """Approach from above, descend, close, lift: the start every task shares."""
    above = rng.uniform(0.06, 0.12)
    dz = rng.uniform(-0.01, 0.005)
    speed = rng.uniform(0.45, 0.8)
    return [
        Phase("approach", lambda p: (grasp_point(p) + [0, 0, above], top_down(yaw(p))), OPEN, 0.015, speed=speed),
        Phase("descend", lambda p: (grasp_point(p["start"]) + [0, 0, dz], top_down(yaw(p["start"]))), OPEN, 0.008,
              speed=0.5 * speed, limit=40),
        Phase("close", lambda p: (p["start"]["eef_pos"], top_down(yaw(p["start"]))), CLOSED, steps=GRIPPER_STEPS + int(rng.integers(0, 4))),
        Phase("lift", lambda p: (lift_to(p), top_down(yaw(p))), CLOSED, 0.02, speed=speed),
    ]


def lift_script(sim: ManipulationSim, rng: np.random.Generator) -> list[Phase]:
    poses = sim.raw_poses()
    yaw = nearest_yaw(yaw_of(poses["object_quat"]), np.pi / 2)
    start = poses["object_pos"].copy()
    goal = start + [rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0.12, 0.22)]
    phases = _grasp_phases(rng, lambda p: p["object_pos"], lambda p: yaw, lambda p: goal)
    return phases + [Phase("hold", lambda p: (goal, top_down(yaw)), CLOSED, steps=int(rng.integers(5, 10)))]


def can_script(sim: ManipulationSim, rng: np.random.Generator) -> list[Phase]:
    scene = sim.scene
    yaw = np.pi / 2 + rng.uniform(-0.3, 0.3)
    goal_xy = (scene.goal_low + scene.goal_high) / 2 + rng.uniform(-0.03, 0.03, 2)
    carry_z = scene.table_z + rng.uniform(0.18, 0.26)
    drop_z = scene.table_z + rng.uniform(0.10, 0.14)
    lift_to = lambda p: np.array([*p["start"]["eef_pos"][:2], carry_z])
    phases = _grasp_phases(rng, lambda p: p["object_pos"], lambda p: yaw, lift_to)
    over = np.array([*goal_xy, carry_z])
    down = np.array([*goal_xy, drop_z])
    return phases + [
        Phase("carry", lambda p: (over, top_down(yaw)), CLOSED, 0.02, speed=rng.uniform(0.7, 1.0), limit=150),
        Phase("lower", lambda p: (down, top_down(yaw)), CLOSED, 0.015, speed=0.5, limit=40),
        Phase("release", lambda p: (down, top_down(yaw)), OPEN, steps=GRIPPER_STEPS),
        Phase("retreat", lambda p: (down + [0, 0, 0.1], top_down(yaw)), OPEN, 0.02),
    ]


def square_script(sim: ManipulationSim, rng: np.random.Generator) -> list[Phase]:
    scene = sim.scene
    poses = sim.raw_poses()
    handle = sim.env.sim.data.site_xpos[sim.env.sim.model.site_name2id(sim.object_model.important_sites["handle"])]
    in_nut = quat_to_matrix(poses["object_quat"]).T @ (handle - poses["object_pos"])
    handle_pos = lambda p: p["object_pos"] + quat_to_matrix(p["object_quat"]) @ in_nut
    # the fingers close across the handle, which points along the nut's x axis
    grasp_yaw = lambda p: nearest_yaw(yaw_of(p["object_quat"]) + np.pi / 2, np.pi)
    carry_z = scene.table_z + rng.uniform(0.20, 0.26)
    lift_to = lambda p: np.array([*p["start"]["eef_pos"][:2], carry_z])
    phases = _grasp_phases(rng, handle_pos, grasp_yaw, lift_to)

    def turn(start: dict) -> float:
        """The eef yaw change that squares the held nut to the peg, of the four that do, the one
        that leaves the nut ahead of the hand (the arm reaches the peg without stretching)."""
        nut_yaw = yaw_of(start["object_quat"])
        offset = start["object_pos"][:2] - start["eef_pos"][:2]
        turns = [-(nut_yaw - k * np.pi / 2) for k in range(-4, 5)]
        turns = [t for t in turns if abs(t) <= 0.55 * np.pi]
        ahead = lambda t: np.cos(t) * offset[0] - np.sin(t) * offset[1]
        return max(turns, key=ahead)

    carry_yaw: list[float] = []  # chosen once, when the carry begins

    def over_peg(height: float):
        def target(p):
            if not carry_yaw:
                carry_yaw.append(yaw_of(p["start"]["eef_quat"]) + turn(p["start"]))
            yaw = carry_yaw[0]
            offset = p["object_pos"][:2] - p["eef_pos"][:2]
            return np.array([*(scene.target_pos[:2] - offset), height]), top_down(yaw)
        return target

    return phases + [
        Phase("carry", over_peg(carry_z), CLOSED, 0.01, speed=rng.uniform(0.6, 0.9), limit=150),
        Phase("align", over_peg(carry_z), CLOSED, speed=0.3, steps=int(rng.integers(8, 14))),
        Phase("lower", over_peg(scene.table_z + rng.uniform(0.06, 0.08)), CLOSED, 0.01, speed=0.3),
        Phase("release", lambda p: (p["start"]["eef_pos"], quat_to_matrix(p["start"]["eef_quat"])), OPEN,
              steps=GRIPPER_STEPS),
        Phase("retreat", lambda p: (p["start"]["eef_pos"] + [0, 0, 0.08], quat_to_matrix(p["start"]["eef_quat"])),
              OPEN, 0.02),
    ]


SCRIPTS = {"lift": lift_script, "can": can_script, "square": square_script}


def run_script(sim: ManipulationSim, phases: list[Phase], max_steps: int = 600, **attrs) -> Episode:
    recorder = EpisodeRecorder(sim)
    steps = 0
    phase_ends: list[int] = []
    for phase in phases:
        start = sim.raw_poses()
        errors: list[tuple[float, float]] = []  # (metres, radians) from the target pose
        while steps < max_steps and len(errors) < (phase.steps or phase.limit):
            poses = {**sim.raw_poses(), "start": start}
            pos, rot = phase.target(poses)
            eef_rot = quat_to_matrix(poses["eef_quat"])
            errors.append((float(np.linalg.norm(pos - poses["eef_pos"])),
                           float(np.linalg.norm(rotation_vector(rot @ eef_rot.T)))))
            if phase.steps is None and (errors[-1][0] < phase.tolerance or _stalled(errors)):
                break
            recorder.step(pose_action(poses["eef_pos"], eef_rot, pos, rot, phase.gripper, phase.speed))
            steps += 1
        phase_ends.append(steps)
    return recorder.finish(phase_ends=phase_ends, **attrs)


def _stalled(errors: list[tuple[float, float]]) -> bool:
    if len(errors) <= STALL_STEPS:
        return False
    gained = np.subtract(errors[-1 - STALL_STEPS], errors[-1])
    return bool((gained < STALL_PROGRESS).all())


def scripted_demo(sim: ManipulationSim, seed: int, max_steps: int = 600) -> Episode:
    """One demonstration from a seeded placement; ``success`` says whether it worked."""
    sim.reset(seed)
    rng = np.random.default_rng(seed)
    return run_script(sim, SCRIPTS[sim.task.name](sim, rng), max_steps, seed=seed)
