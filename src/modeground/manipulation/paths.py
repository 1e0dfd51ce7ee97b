"""End-effector paths and their counterfactual perturbations, for any arm domain.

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
does not depend on which worker runs it or on what ran before. A domain gives the path
(:class:`Path`) and runs the simulator; :class:`PathTracker` says, step by step, where
the hand should be and what the gripper does. Active sampling's choice among drawn
perturbations (:func:`pick_uncertain`) is here too, since it reads only their spans.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

KINDS = ("none", "detour", "impulse", "gripper", "detour+gripper", "push+release", "stop")
GRIPPER_TRAVEL_STEPS = 10  # robosuite's Panda: the command moves the fingers 0.2 per step, open to closed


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
    commands (positive: closing), and ``start_state``, whatever the domain restores
    before replaying (robosuite: the MuJoCo state; Meta-World: the reset's placement)."""

    pos: np.ndarray
    rot: np.ndarray
    gripper: np.ndarray
    start_state: np.ndarray

    def __len__(self) -> int:
        return len(self.pos)


def draw_perturbation(kind: str, path: Path, table_z: float, config: ReplayConfig,
                      rng: np.random.Generator) -> Perturbation:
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


def release_onset(episode, travel_steps: int = GRIPPER_TRAVEL_STEPS) -> tuple[str, int, int]:
    """A replay's letting go of a gripped object as the outcome loss reads it, with the
    control steps ``[start, stop)`` it spans; ``("", 0, 0)`` for any other replay.
    ``episode``: ``actions (T, A)`` (the gripper command last, positive: closing) and
    ``attrs["perturbation"]`` as the replay recorded it.

    - ``("gripper release", toggle start, toggle end)``: a ``gripper`` toggle that opened a
      gripper the demonstration had held closed for at least ``travel_steps``, the
      gripper's time to close (so the object was gripped, and the toggle let go of it);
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
    if held_from < travel_steps or not (episode.actions[held_from - travel_steps:toggle, -1] > 0).all():
        return "", 0, 0  # held closed by the demonstration's own commands up to the toggle
    name = "gripper release" if kind == "gripper" else "push release"
    return name, toggle, min(toggle + p["toggle_steps"], len(episode))


def perturbation_span(p: Perturbation) -> tuple[int, int]:
    """The demonstration steps a perturbation acts over, first and last: a detour from X to
    Y, an impulse's steps from X, a toggle's steps (both, where it has both)."""
    spans = []
    if p.kind in ("detour", "detour+gripper"):
        spans.append((p.start, p.end))
    if p.kind in ("impulse", "push+release"):
        spans.append((p.start, p.start + p.steps))
    if p.toggle_start >= 0:
        spans.append((p.toggle_start, p.toggle_start + p.toggle_steps))
    if not spans:
        return p.start, p.start
    return min(a for a, _ in spans), max(b for _, b in spans)


def pick_uncertain(pool: list[tuple[int, Perturbation]], step_uncertainty: list[np.ndarray], count: int,
                   rng: np.random.Generator) -> list[tuple[int, Perturbation]]:
    """``count`` of the (demo index, perturbation) pairs of ``pool``, drawn without
    replacement with probabilities in proportion to the largest uncertainty
    (``step_uncertainty[demo]: (T,)``) over each one's :func:`perturbation_span`, in
    ``pool``'s order; every candidate keeps a floor of a hundredth of the mean weight."""
    weights = np.array([float(step_uncertainty[demo][slice(first, max(first, last) + 1)].max(initial=0.0))
                        for demo, p in pool for first, last in [perturbation_span(p)]])
    weights = weights + 0.01 * max(weights.mean(), 1e-12)
    pick = rng.choice(len(pool), size=min(count, len(pool)), replace=False, p=weights / weights.sum())
    return [pool[i] for i in np.sort(pick)]


MOTIONS = ("impulse",)  # the perturbations that move the hand off its path and back, skipping nothing


def motion_onset(episode) -> tuple[str, int, int]:
    """Where a replay's hand left its path, for the outcome loss, with the control step
    ``[start, start + 1)`` it left at: ``(kind, start, start + 1)`` for a ``detour`` or an
    ``impulse`` whose record holds that step (``push_began``), else ``("", 0, 0)``."""
    p = episode.attrs.get("perturbation") or {}
    began = p.get("push_began", -1)
    if p.get("kind") not in MOTIONS or not 0 <= began < len(episode):
        return "", 0, 0
    return p["kind"], began, began + 1


def stop_onset(episode) -> tuple[str, int, int]:
    """Where a ``stop`` replay came to rest, for the outcome loss: ``("stop", T - 1, T)``, its
    last step (the hand held at the stop point; the task is done there or it is not), else
    ``("", 0, 0)``."""
    p = episode.attrs.get("perturbation") or {}
    if p.get("kind") != "stop":
        return "", 0, 0
    return "stop", len(episode) - 1, len(episode)
