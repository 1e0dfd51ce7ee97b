"""One policy episode in the simulator, under a setting's disturbances, and what it tells:
success, the disturbances and the monitor's events, and for a failure the transition of
the true modes that broke the plan (when and where) beside what the classifier saw."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from modeground.domains.robosuite.control import OPEN
from modeground.domains.robosuite.disturbances import DisturbanceConfig, EpisodeDraw
from modeground.domains.robosuite.modes import current_modes
from modeground.domains.robosuite.sim import ManipulationSim


@dataclass
class EpisodeRecord:
    """``features: (T, D)`` the states the policy acted on, ``eef_pos``/``object_pos: (T, 3)``,
    ``contact: (T,)``; ``events``: disturbances and the monitor's events, by step."""

    method: str
    setting: str
    member: int
    index: int
    success: bool
    features: np.ndarray
    eef_pos: np.ndarray
    object_pos: np.ndarray
    contact: np.ndarray
    events: list[dict] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return len(self.features)

    @property
    def dropped(self) -> bool:
        return any(e["kind"] == "drop" for e in self.events)


class Dropper:
    """The drop setting's trigger: forces the gripper open once the object is held and
    lifted ``lift`` above where it rested when last out of the hand (objects settle a
    centimetre after a reset), until it is out of the hand and at rest (or
    ``config.drop_steps`` passed)."""

    def __init__(self, config: DisturbanceConfig, rest_z: float, lift: float):
        self.config, self.rest_z, self.lift = config, rest_z, lift
        self.began: int | None = None
        self.done = False

    def forced_open(self, step: int, contact: bool, object_pos: np.ndarray, speed: float) -> bool:
        if self.done:
            return False
        if self.began is None:
            if not contact:
                self.rest_z = float(object_pos[2])
            elif object_pos[2] - self.rest_z >= self.lift:
                self.began = step
            return self.began is not None
        settled = not contact and speed < 0.01 and step - self.began > 5
        if settled or step - self.began >= self.config.drop_steps:
            self.done = True
        return not self.done


def run_episode(sim: ManipulationSim, policy, method: str, setting: str, draw: EpisodeDraw, member: int,
                horizon: int, config: DisturbanceConfig, frames: list | None = None) -> EpisodeRecord:
    """Episode ``draw`` of ``policy``'s training seed ``member`` (a Policy acting on one
    state at a time) under ``setting`` (clean, perturbed or drop); it ends at success or
    after ``horizon`` steps. ``frames``: a list the camera's view of each state is added to
    (a simulator made with ``rendering``)."""
    sim.reset(draw.placement)
    rows: dict[str, list] = {"features": [], "object_pos": [], "contact": []}
    events: list[dict] = []
    signals = sim.signals()
    policy.reset(np.array([member]), signals.features[None])
    dropper = Dropper(config, float(signals.object_pos[2]), sim.task.drop_lift) if setting == "drop" else None
    previous_object = signals.object_pos
    for step in range(horizon):
        if signals.success:
            break
        rows["features"].append(signals.features)
        rows["object_pos"].append(signals.object_pos)
        rows["contact"].append(signals.contact)
        if frames is not None:
            frames.append(sim.frame())
        action = policy.act(np.array([0]), signals.features[None])[0].astype(np.float64)
        if setting == "perturbed":
            action = _perturbed(action, draw, step, config, events)
        elif dropper is not None:
            speed = float(np.linalg.norm(signals.object_pos - previous_object))
            if dropper.forced_open(step, signals.contact, signals.object_pos, speed):
                if dropper.began == step:
                    events.append({"step": step, "kind": "drop"})
                action[:6], action[6] = 0.0, OPEN  # the hand holds still while it lets go
        previous_object = signals.object_pos
        sim.step(np.clip(action, -1.0, 1.0))
        signals = sim.signals()
    events += [e.to_dict() for e in policy.events(0)]
    events.sort(key=lambda e: e["step"])
    names = sim.task.feature_names
    features = np.array(rows["features"], np.float32).reshape(-1, len(names))
    eef = [names.index(f"robot0_eef_pos[{i}]") for i in range(3)]  # the hand's position, read off the features
    return EpisodeRecord(method, setting, member, draw.index, bool(signals.success), features, features[:, eef],
                         np.array(rows["object_pos"], np.float32).reshape(-1, 3), np.array(rows["contact"], bool),
                         events=events)


def _perturbed(action: np.ndarray, draw: EpisodeDraw, step: int, config: DisturbanceConfig,
               events: list[dict]) -> np.ndarray:
    action = action.copy()
    push = draw.push(step, config)
    action[:3] += push
    if any(start == step for start, _ in draw.pushes):
        events.append({"step": step, "kind": "push", "direction": [round(float(v), 3) for v in push]})
    if draw.forced_open(step):
        if any(start == step for start, _ in draw.openings):
            events.append({"step": step, "kind": "gripper_open"})
        action[6] = OPEN
    return action


def explain(record: EpisodeRecord, task, scene, predict, feasibility: np.ndarray, names: list[str]) -> dict:
    """Why a failed episode failed. Its true modes (:func:`.modes.current_modes`) change; a
    change that goes back or skips what the plan allows breaks the plan. The explanation
    names the last such change (the one the episode did not recover from; ``breaks`` lists
    them all), its step, where the hand and the object were, the classifier's modes just
    before and after, and the disturbances before it; where no change broke the plan, the
    mode the episode timed out in."""
    if record.steps == 0:
        return {"kind": "timeout", "step": 0, "text": "the episode had no steps"}
    true = current_modes(task, scene, record.contact, record.object_pos)
    predicted = predict(record.features)
    head = f"{record.method} episode {record.index} (policy seed {record.member}, {record.setting})"
    base = {"method": record.method, "setting": record.setting, "episode": record.index, "seed": record.member}
    changes = np.flatnonzero(true[1:] != true[:-1]) + 1
    breaks = [int(t) for t in changes if true[t] < true[t - 1] or feasibility[true[t - 1], true[t]] != 0]
    if not breaks:
        last = int(true[-1])
        return {**base, "kind": "timeout", "step": record.steps, "true_from": last, "true_to": last, "breaks": [],
                "text": f"{head}: did not succeed in {record.steps} steps; it was last in {names[last]}"}
    t = breaks[-1]
    a, b = int(true[t - 1]), int(true[t])
    kind = "setback" if b < a else "skip"
    where = ", ".join(f"{v:.2f}" for v in record.eef_pos[t])
    what = ", ".join(f"{v:.2f}" for v in record.object_pos[t])
    causes = [e["kind"] for e in record.events if e["kind"] in ("push", "gripper_open", "drop") and e["step"] <= t]
    text = (f"{head}: {kind} {names[a]} -> {names[b]} at step {t}" + (f" ({len(breaks)} in all)" if len(breaks) > 1
            else "") + f", hand at ({where}), object at ({what}); the classifier saw {names[predicted[t - 1]]} -> "
            f"{names[predicted[t]]}" + (f"; after {', '.join(causes)}" if causes else "") +
            f"; the episode ended in {names[int(true[-1])]}")
    return {**base, "kind": kind, "step": t, "true_from": a, "true_to": b, "breaks": breaks,
            "predicted_from": int(predicted[t - 1]), "predicted_to": int(predicted[t]),
            "eef_pos": record.eef_pos[t].round(4).tolist(), "object_pos": record.object_pos[t].round(4).tolist(),
            "text": text}
