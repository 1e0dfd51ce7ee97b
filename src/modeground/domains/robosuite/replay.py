"""Counterfactual replays of demonstrations in MuJoCo, labelled by the simulator.

A replay restores a demonstration's first state and follows its end-effector path with a
tracker that advances along the path by progress, one recorded step at most per control
step (so pauses, like a closing gripper, keep their length), while one perturbation acts:

- ``detour``: the paper's X-Z-Y detour in end-effector space: at path point X the hand
  leaves for a random point Z, then rejoins the path at a later point Y, skipping X..Y;
- ``impulse``: the authors' Gaussian impulse: the target is pulled toward Z with a
  Gaussian profile in time, then the replay goes on from where it was;
- ``gripper``: the gripper command is inverted (open <-> close) for some steps;
- ``detour+gripper``: a detour and an independent gripper toggle;
- ``push+release``: an impulse toward a point beside the path (horizontal, a few cm), the
  gripper toggled at its peak: letting go while the hand is pushed off its path. Beyond
  the paper: it fails wherever only the hand holds the object in place and succeeds where
  something else does (a nut already around its peg), so its outcome changes where such
  a mode begins, which a release on the path does not show (history/manipulation-measurements.md);
- ``stop``: the replay halts at a random path point and holds there (an execution cut
  short; whether the task is already done there says where the final mode begins);
- ``none``: a plain replay.

Every random choice is drawn up front from the seed (:func:`plan_replays`), so a replay
does not depend on which worker runs it or on what ran before.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from modeground.domains.robosuite.control import pose_action, quat_to_matrix
from modeground.domains.robosuite.episode import Episode, EpisodeRecorder
from modeground.domains.robosuite.sim import ManipulationSim

KINDS = ("none", "detour", "impulse", "gripper", "detour+gripper", "push+release", "stop")
GRIPPER_TRAVEL_STEPS = 10  # the command moves the fingers 0.2 per step: fully open to closed


@dataclass(frozen=True)
class ReplayConfig:
    """``kinds``: the mixture replays are drawn from, uniformly (``stop`` is left out by
    default: on Lift it changed accuracy by 0.006, on Can it cost 0.1;
    history/manipulation-measurements.md). Distances in metres."""

    kinds: tuple[str, ...] = ("detour", "impulse", "gripper", "detour+gripper")
    detour_range: float = 0.2       # Z uniform in a box of this half-width around X (z above the table)
    detour_skip: tuple[int, int] = (5, 40)       # path steps from X to Y
    impulse_steps: tuple[int, int] = (10, 30)
    push_range: tuple[float, float] = (0.03, 0.06)  # push+release: how far beside the path, horizontally
    gripper_steps: tuple[int, int] = (5, 30)
    tolerance: float = 0.015        # how close counts as "at" a path point
    lookahead: int = 3
    settle_steps: int = 15          # held at the path's end before the success check
    success_hold: int | None = 10   # the replay ends once the success check has held this many steps; None: never
    extra_steps: int = 200          # a replay stuck behind an obstacle ends this far past the demo's length


@dataclass(frozen=True)
class Perturbation:
    """``start``: path index X (detour, impulse, push) or control step (gripper toggle's
    ``toggle_start``); ``end``: path index Y; ``point``: Z. A ``push+release`` is planned
    with ``toggle_start`` -1: its toggle begins at the impulse's peak, and the replay's
    record (:func:`replay`) holds the control steps where the push and the toggle began."""

    kind: str = "none"
    start: int = 0
    end: int = 0
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    steps: int = 0
    toggle_start: int = -1
    toggle_steps: int = 0

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


@dataclass
class Path:
    """A demonstration's end-effector path: ``pos (T, 3)``, ``rot (T, 3, 3)``, ``gripper (T,)``
    commands, and ``start_state (S,)`` to restore before replaying."""

    pos: np.ndarray
    rot: np.ndarray
    gripper: np.ndarray
    start_state: np.ndarray

    @classmethod
    def of(cls, task, episode: Episode) -> Path:
        names = task.feature_names
        pos = episode.features[:, [names.index(f"robot0_eef_pos[{i}]") for i in range(3)]]
        quat = episode.features[:, [names.index(f"robot0_eef_quat[{i}]") for i in range(4)]]
        return cls(pos.astype(np.float64), np.array([quat_to_matrix(q) for q in quat]),
                   episode.actions[:, 6].astype(np.float64), episode.states[0])

    def __len__(self) -> int:
        return len(self.pos)


def draw_perturbation(kind: str, path: Path, table_z: float, config: ReplayConfig, rng: np.random.Generator) -> Perturbation:
    n = len(path)
    fields: dict = {"kind": kind}
    if kind == "stop":
        fields["start"] = int(rng.integers(1, n - 1))
    if kind == "push+release":
        return draw_push_release(path, int(rng.integers(1, n - 2)), config, rng)
    if kind in ("detour", "impulse", "detour+gripper"):
        start = int(rng.integers(1, n - 2))
        point = path.pos[start] + rng.uniform(-config.detour_range, config.detour_range, 3)
        point[2] = max(point[2], table_z + 0.02)
        fields.update(start=start, point=tuple(float(x) for x in point))
        if kind == "impulse":
            fields["steps"] = int(rng.integers(*config.impulse_steps))
        else:
            fields["end"] = int(min(n - 1, start + rng.integers(*config.detour_skip)))
    if kind in ("gripper", "detour+gripper"):
        fields.update(toggle_start=int(rng.integers(0, n)), toggle_steps=int(rng.integers(*config.gripper_steps)))
    return Perturbation(**fields)


def draw_push_release(path: Path, start: int, config: ReplayConfig, rng: np.random.Generator) -> Perturbation:
    """A ``push+release`` at path index ``start``: toward a point ``config.push_range`` beside
    the path in a uniform horizontal direction."""
    angle, distance = rng.uniform(0, 2 * np.pi), rng.uniform(*config.push_range)
    point = path.pos[start] + distance * np.array([np.cos(angle), np.sin(angle), 0.0])
    return Perturbation(kind="push+release", start=start, point=tuple(float(x) for x in point),
                        steps=int(rng.integers(*config.impulse_steps)),
                        toggle_steps=int(rng.integers(*config.gripper_steps)))


def plan_replays(paths: list[Path], count: int, table_z: float, config: ReplayConfig,
                 rng: np.random.Generator) -> list[tuple[int, Perturbation]]:
    """``count`` (demo index, perturbation) pairs, demos taken in turn, kinds drawn uniformly from ``rng``."""
    plan = []
    for i in range(count):
        demo = i % len(paths)
        kind = config.kinds[int(rng.integers(len(config.kinds)))]
        plan.append((demo, draw_perturbation(kind, paths[demo], table_z, config, rng)))
    return plan


class PathTracker:
    """Chooses the pose target and gripper command for each control step."""

    def __init__(self, path: Path, perturbation: Perturbation, config: ReplayConfig):
        self.path, self.p, self.config = path, perturbation, config
        self.last = perturbation.start if perturbation.kind == "stop" else len(path) - 1
        self.index = 0        # progress along the path
        self.step_count = 0
        self.leg = "path"     # detour legs: "to_z", "to_y"; impulse (push+release too): "impulse"
        self.leg_steps = 0
        self.push_began = -1  # the control step where the leg off the path began (recorded for push+release)
        self.toggle_start = perturbation.toggle_start  # push+release: set at the impulse's peak

    @property
    def done(self) -> bool:
        return self.index >= self.last and self.leg == "path"

    def command(self, eef_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        path, p, cfg = self.path, self.p, self.config
        if self.leg == "path" and self.index == p.start and p.kind in ("detour", "detour+gripper", "impulse",
                                                                       "push+release") and self.leg_steps == 0:
            self.leg = "impulse" if p.kind in ("impulse", "push+release") else "to_z"
            self.push_began = self.step_count
        here = self.index  # never past the path's end: the tracker stops at self.last, a detour rejoins at p.end
        if self.leg == "to_z":
            target, rot = np.array(p.point), path.rot[here]
            self.leg_steps += 1
            if np.linalg.norm(eef_pos - target) < cfg.tolerance or self.leg_steps > 60:
                self.leg = "to_y"
        elif self.leg == "to_y":
            target, rot = path.pos[p.end], path.rot[p.end]
            self.leg_steps += 1
            if np.linalg.norm(eef_pos - target) < cfg.tolerance or self.leg_steps > 120:
                self.leg, self.index = "path", p.end
        elif self.leg == "impulse":
            t = self.leg_steps / max(1, p.steps)
            pull = np.exp(-0.5 * ((t - 0.5) / 0.2) ** 2)
            target, rot = path.pos[here] + pull * (np.array(p.point) - path.pos[here]), path.rot[here]
            if p.kind == "push+release" and self.leg_steps == p.steps // 2:
                self.toggle_start = self.step_count
            self.leg_steps += 1
            if self.leg_steps >= p.steps:
                self.leg = "path"
        else:
            ahead = min(self.index + cfg.lookahead, self.last)
            target, rot = path.pos[ahead], path.rot[ahead]
            if self.index < self.last and np.linalg.norm(eef_pos - path.pos[self.index + 1]) < cfg.tolerance + \
                    np.linalg.norm(path.pos[self.index + 1] - path.pos[self.index]):
                self.index += 1
        gripper = path.gripper[self.index]
        if 0 <= self.toggle_start <= self.step_count < self.toggle_start + p.toggle_steps:
            gripper = -gripper
        self.step_count += 1
        return target, rot, float(gripper)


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


def release_onset(episode: Episode) -> tuple[str, int, int]:
    """A replay's letting go of a gripped object as the outcome loss reads it, with the
    control steps ``[start, stop)`` it spans; ``("", 0, 0)`` for any other replay.

    - ``("gripper release", toggle start, toggle end)``: a ``gripper`` toggle that opened a
      gripper the demonstration had held closed for at least ``GRIPPER_TRAVEL_STEPS``
      (so the object was gripped, and the toggle let go of it);
    - ``("push release", toggle start, toggle end)``: a ``push+release`` whose push began
      with the gripper held closed that long, and whose toggle at the push's peak opened
      it. Like any release it begins where the gripper opens, in the state the push led
      to: read at the push's start instead, Can 0 became a shifted grounding
      (history/manipulation-measurements.md, "Push releases").

    Left out: toggles that begin by closing an open gripper, or open one still closing:
    what decides them is where their span ends (a grasp delayed past the moment the
    demonstration lifts), not where they begin; and detours mixed with a toggle."""
    p = episode.attrs.get("perturbation") or {}
    kind, toggle = p.get("kind"), p.get("toggle_start", -1)
    held_from = {"gripper": toggle, "push+release": p.get("push_began", -1)}.get(kind, -1)
    if not 0 <= held_from <= toggle < len(episode) or episode.actions[toggle, -1] >= 0:
        return "", 0, 0
    if held_from < GRIPPER_TRAVEL_STEPS or \
            not (episode.actions[held_from - GRIPPER_TRAVEL_STEPS:toggle, -1] > 0).all():
        return "", 0, 0  # held closed by the demonstration's own commands up to the toggle
    name = "gripper release" if kind == "gripper" else "push release"
    return name, toggle, min(toggle + p["toggle_steps"], len(episode))
