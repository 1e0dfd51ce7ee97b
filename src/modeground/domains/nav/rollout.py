"""Batched rollouts: every running episode steps at once, policy inference included."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modeground.domains.nav.batch import EpisodeDraws, NavBatch, PerturbationConfig
from modeground.domains.nav.task import PolygonTask
from modeground.policies import Policy
from modeground.policies.monitor import Failure


@dataclass
class RolloutResult:
    """``status: (E,)`` NavBatch codes; ``steps: (E,)``; ``lengths: (E,)``
    states per episode; ``failures`` for every episode that did not succeed;
    ``trajectories: (R, max_steps+1, 2)`` for the first R episodes (NaN after their end)."""

    status: np.ndarray
    steps: np.ndarray
    failures: list[Failure]
    trajectories: np.ndarray
    lengths: np.ndarray

    @property
    def success(self) -> np.ndarray:
        return self.status == NavBatch.SUCCESS


def rollout(task: PolygonTask, policy: Policy, draws: EpisodeDraws, members: np.ndarray | None = None,
            perturb: bool = False, max_steps: int = 1500, classifier=None, record: int = 0,
            perturbation: PerturbationConfig = PerturbationConfig()) -> RolloutResult:
    """Runs ``len(draws)`` episodes to their end; ``classifier`` (optional) names the
    predicted modes around each failure."""
    members = np.zeros(len(draws), dtype=np.int64) if members is None else members
    env = NavBatch(task, draws, perturb, max_steps, perturbation)
    record = min(record, len(draws))
    trajectories = np.full((record, max_steps + 1, 2), np.nan, dtype=np.float32)
    trajectories[:, 0] = env.states[:record]
    before = env.states.copy()
    policy.reset(members, env.states.copy())
    while len(index := env.running):
        before[index] = env.states[index]
        new = env.step(index, policy.act(index, env.states[index]))
        kept = index < record
        trajectories[index[kept], env.steps[index[kept]]] = new[kept]
    return RolloutResult(env.status, env.steps, _failures(env, before, classifier), trajectories, env.steps + 1)


def _failures(env: NavBatch, before: np.ndarray, classifier) -> list[Failure]:
    failures = []
    invalid = sorted(env.failure)
    predicted = {}
    if classifier is not None and invalid:
        around = np.stack([np.stack([before[e], env.failure[e][3]]) for e in invalid])
        predicted = dict(zip(invalid, classifier.predict(around)))
    for e in invalid:
        step, a, b, where = env.failure[e]
        p = predicted.get(e)
        failures.append(Failure(e, step, a, b, (float(where[0]), float(where[1])),
                                None if p is None else int(p[0]), None if p is None else int(p[1])))
    for e in np.flatnonzero(env.status == NavBatch.TIMEOUT):
        failures.append(Failure(int(e), int(env.steps[e]), int(env.modes[e]), int(env.modes[e]),
                                (float(env.states[e, 0]), float(env.states[e, 1])), timeout=True))
    return sorted(failures, key=lambda f: f.episode)
