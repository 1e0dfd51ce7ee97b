"""Policies whose actions are commands rather than state changes (a robot arm's controller
input): BC from the features to the demonstrated action, and GLiDE+BC, one BC per mode of
the classifier's segmentation of the demonstrations with a pseudo-attractor per mode,
the mode chosen at run time by the :class:`~modeground.policies.monitor.ModeMonitor`.

Pseudo-attractors (the paper's "Mode-Based Motion Generation", as the authors' evaluation
code applies them): the attractor of mode k is the mean, over the demonstrations, of a
point at the last state of mode k before the next mode begins (the goal mode: the final
state); the action is nudged down the gradient of ``exp(||x - a|| / T)`` with a small
coefficient. The point is read from the features the domain names per mode
(:class:`AttractorSpace`): the authors' end-effector position, or the feature the plan
names as the mode's goal. Only the classifier's modes are used; the authors' code read
the simulator's true mode here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from modeground.errors import InputError
from modeground.policies.bc import BCConfig, fit_mode_regressors, fit_regressors, mode_datasets
from modeground.policies.chunking import ChunkEnsemble, action_chunks
from modeground.policies.monitor import ModeMonitor


@dataclass(frozen=True)
class AttractorSpace:
    """Where each mode's attractor lives: ``columns[k]`` the state columns of mode k's
    point (empty: mode k has none), ``signs[k]`` +1 where the point moves with the action's
    ``action_columns`` (a position command) and -1 where it moves against them (an object
    minus the hand)."""

    columns: tuple[tuple[int, ...], ...]
    signs: tuple[float, ...]
    action_columns: tuple[int, ...]


CONDITIONINGS = ("split", "input")


@dataclass(frozen=True)
class ActionBCConfig:
    bc: BCConfig = field(default_factory=lambda: BCConfig(hidden=(256, 256), epochs=100, lr=1e-3, batch_size=256))
    attractor_weight: float = 0.1  # the coefficient of the attractor's gradient, in action units
    temperature: float = 1.0       # T of exp(||x - a|| / T), in the point's units (metres)
    patience: int = 3              # steps a return to an earlier mode must hold before the plan is asked
    margin: int = 10               # steps of the neighbouring modes each mode's BC also learns from (split)
    # "split": one network per mode on that mode's steps and the margin's, the paper's per-mode BC;
    # "input": one network on every step with the step's mode, one-hot, as an input
    conditioning: str = "split"
    # commands predicted per step (chunking.py); 1: the next command only, the paper's BC
    chunk: int = 1
    chunk_decay: float = 0.0       # weight exp(-decay * age) of an older chunk's say on this step

    def __post_init__(self) -> None:
        if self.conditioning not in CONDITIONINGS:
            raise InputError(f"option '--conditioning' is {self.conditioning!r}; expected one of "
                             f"{', '.join(CONDITIONINGS)}")
        if self.chunk < 1:
            raise InputError(f"option '--chunk' is {self.chunk}; expected at least 1 (commands predicted per step)")


def action_pairs(states: list[np.ndarray], actions: list[np.ndarray], chunk: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Demonstrations ``states[i]: (T_i, D)``, ``actions[i]: (T_i, A)`` -> ``(N, D)``,
    ``(N, chunk * A)``: each step's next ``chunk`` actions."""
    targets = [action_chunks(np.asarray(a), chunk) for a in actions]
    return np.concatenate(states).astype(np.float32), np.concatenate(targets).astype(np.float32)


class ActionBC:
    """Mode-agnostic BC: one regressor per training seed, on every demonstration step."""

    name = "bc"

    def __init__(self, states: list[np.ndarray], actions: list[np.ndarray], seeds: list[int],
                 config: ActionBCConfig = ActionBCConfig()):
        x, y = action_pairs(states, actions, config.chunk)
        self.model = fit_regressors([x] * len(seeds), [y] * len(seeds), config.bc, seeds)
        self.config, self.action_dim = config, actions[0].shape[1]

    def reset(self, members: np.ndarray, states: np.ndarray) -> None:
        self.members = members
        self.ensemble = ChunkEnsemble(len(members), self.config.chunk, self.action_dim, self.config.chunk_decay)

    def act(self, index: np.ndarray, states: np.ndarray) -> np.ndarray:
        return np.clip(self.ensemble.play(index, self.model.predict(states, self.members[index])), -1.0, 1.0)

    def events(self, episode: int) -> list:
        return []


def near_modes(modes: np.ndarray, num_modes: int, margin: int) -> np.ndarray:
    """``modes: (T,)`` -> ``(T, K) bool``: step t is within ``margin`` steps of a step in mode
    k. The policy of a mode then carries on a little past where the classifier ends it,
    so that the hand-over at a boundary the classifier places late or early does not
    stall between two policies that each stop short of it."""
    inside = modes[:, None] == np.arange(num_modes)
    out = inside.copy()
    for shift in range(1, margin + 1):
        out[shift:] |= inside[:-shift]
        out[:-shift] |= inside[shift:]
    return out


def mode_attractors(states: list[np.ndarray], modes: list[np.ndarray],
                    space: AttractorSpace) -> list[np.ndarray | None]:
    """Per mode k the mean point (``space.columns[k]``) at the last state of mode k before a
    later mode first begins, in the demonstrations that make that change; the goal mode's
    at the final state. None for a mode without columns or that no demonstration leaves."""
    num_modes = len(space.columns)
    out: list[np.ndarray | None] = []
    for k, columns in enumerate(space.columns):
        points = []
        for s, m in zip(states, modes):
            if k == num_modes - 1:
                points.append(s[-1, list(columns)])
                continue
            later = np.flatnonzero(m[1:] > k) + 1
            if len(later) and m[later[0] - 1] == k:
                points.append(s[later[0] - 1, list(columns)])
        out.append(np.mean(points, axis=0) if columns and points else None)
    return out


class ModeActionBC:
    """Per training seed, one BC regressor per mode, trained on the demonstration steps the
    classifier puts in that mode and within ``margin`` steps of it (``conditioning="split"``),
    or one regressor on every step that reads the step's mode as an input (``"input"``); at
    run time each episode's monitor picks the mode.

    ``predict(states: (..., D)) -> (...)`` is the classifier, ``resume`` the replanner the
    monitors ask after a setback (None: resume where the classifier says)."""

    name = "glide_bc"

    def __init__(self, predict, feasibility: np.ndarray, states: list[np.ndarray], actions: list[np.ndarray],
                 space: AttractorSpace, seeds: list[int], config: ActionBCConfig = ActionBCConfig(), resume=None):
        self.predict, self.feasibility, self.space, self.config = predict, feasibility, space, config
        self.resume = resume
        self.num_modes = len(feasibility)
        demo_modes = [predict(s) for s in states]
        x, y = action_pairs(states, actions, config.chunk)
        step_modes = np.concatenate(demo_modes)
        if config.conditioning == "input":
            inputs = self.with_mode(x, step_modes)
            self.model = fit_regressors([inputs] * len(seeds), [y] * len(seeds), config.bc, seeds)
        else:
            near = np.concatenate([near_modes(m, self.num_modes, config.margin) for m in demo_modes])
            self.model = fit_mode_regressors(mode_datasets(x, y, near), seeds, config.bc, shared_inputs=x)
        self.attractors = mode_attractors(states, demo_modes, space)
        self.demo_steps = [int((step_modes == k).sum()) for k in range(self.num_modes)]
        self.action_dim = actions[0].shape[1]

    def reset(self, members: np.ndarray, states: np.ndarray) -> None:
        self.members = members
        self.ensemble = ChunkEnsemble(len(members), self.config.chunk, self.action_dim, self.config.chunk_decay)
        self.monitors = [ModeMonitor(self.feasibility, self.resume, self.config.patience) for _ in members]
        self.steps = np.zeros(len(members), dtype=np.int64)

    def act(self, index: np.ndarray, states: np.ndarray) -> np.ndarray:
        predicted = self.predict(states)
        before = np.array([self.monitors[e].mode for e in index])
        modes = np.array([self.monitors[e].update(int(self.steps[e]), p, s)
                          for e, p, s in zip(index, predicted, states)], dtype=np.int64)
        self.steps[index] += 1
        for e in index[modes != before]:  # a new mode's policy does not finish the last one's chunks
            self.ensemble.clear(e)
        if self.config.conditioning == "input":
            outputs = self.model.predict(self.with_mode(states, modes), self.members[index])
        else:
            outputs = self.model.predict(states, self.members[index] * self.num_modes + modes)
        actions = self.ensemble.play(index, outputs)
        for row, mode in enumerate(modes):
            actions[row, list(self.space.action_columns)] -= self.attractor_push(states[row], mode)
        return np.clip(actions, -1.0, 1.0)

    def with_mode(self, states: np.ndarray, modes: np.ndarray) -> np.ndarray:
        """``states: (N, D)``, ``modes: (N,)`` -> ``(N, D + K) float32``, the mode appended one-hot."""
        return np.concatenate([states, np.eye(self.num_modes, dtype=np.float32)[modes]], axis=1).astype(np.float32)

    def attractor_push(self, state: np.ndarray, mode: int) -> np.ndarray:
        """``weight * d/dx exp(||p - a|| / T)`` with respect to the action's position command
        (zero for a mode without an attractor)."""
        attractor = self.attractors[mode]
        if attractor is None or self.config.attractor_weight == 0:
            return np.zeros(len(self.space.action_columns))
        offset = state[list(self.space.columns[mode])] - attractor
        distance = max(float(np.linalg.norm(offset)), 1e-9)
        t = self.config.temperature
        return self.config.attractor_weight * np.exp(distance / t) / t * self.space.signs[mode] * offset / distance

    def mode(self, episode: int) -> int:
        return self.monitors[episode].mode

    def events(self, episode: int) -> list:
        return self.monitors[episode].events
