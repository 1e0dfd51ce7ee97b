"""The paper's Table 1: success rates of BC, GLiDE+BC and GLiDE+Planning, with and
without external perturbations, neural policies over several training seeds.

All seeds' episodes run as one batch: episode e of seed s is episode e of every other
seed too (the same start and the same perturbations), so methods and seeds differ only
in what they do.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from modeground.domains.nav.batch import EpisodeDraws, PerturbationConfig, step_space
from modeground.domains.nav.rollout import RolloutResult, rollout
from modeground.domains.nav.task import PolygonTask
from modeground.policies import Policy
from modeground.policies.bc import BCConfig, BCPolicy
from modeground.policies.mode_bc import ModeBCConfig, ModeBCPolicy
from modeground.policies.planner import PlannerConfig, PlanningPolicy
from modeground.spec import TaskSpec

METHODS = ("bc", "glide_bc", "glide_planning")


@dataclass(frozen=True)
class PolicyEvalConfig:
    episodes: int = 1000
    seeds: int = 10
    max_steps: int = 1500
    failures_kept: int = 10  # failure explanations written per method and setting
    bc: BCConfig = field(default_factory=BCConfig)
    mode_bc: ModeBCConfig = field(default_factory=ModeBCConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    perturbation: PerturbationConfig = field(default_factory=PerturbationConfig)


def make_policy(name: str, classifier, spec: TaskSpec, demos: np.ndarray, task: PolygonTask, seeds: list[int],
                config: PolicyEvalConfig) -> Policy:
    """``demos: (M, T, 2)`` successful demonstrations; one trained policy per seed."""
    if name == "bc":
        return BCPolicy(demos, seeds, config.bc)
    if name == "glide_bc":
        return ModeBCPolicy(classifier, spec.feasibility_matrix(), demos, step_space(task), seeds, config.bc, config.mode_bc)
    if name == "glide_planning":
        return PlanningPolicy(classifier, spec.feasibility_matrix(), demos, step_space(task), seeds, config.planner)
    raise ValueError(f"unknown policy {name!r}; expected one of {', '.join(METHODS)}")


def run_episodes(task: PolygonTask, policy: Policy, classifier, config: PolicyEvalConfig, seed: int, seeds: int,
                 perturb: bool, record: int = 0) -> RolloutResult:
    """``config.episodes`` episodes for each of ``seeds`` trained policies, batched."""
    draws = EpisodeDraws.draw(task, config.episodes, seed, config.perturbation)
    members = np.repeat(np.arange(seeds), config.episodes)
    return rollout(task, policy, draws[np.tile(np.arange(config.episodes), seeds)], members, perturb,
                   config.max_steps, classifier, record, config.perturbation)


def summarise(result: RolloutResult, seeds: int, names: list[str], feasibility: np.ndarray, kept: int) -> dict:
    per_seed = result.success.reshape(seeds, -1).mean(1)
    episodes = result.success.size // seeds
    if seeds > 1:
        stderr = float(per_seed.std(ddof=1) / np.sqrt(seeds))
    else:  # one seed: the binomial standard error over its episodes
        stderr = float(np.sqrt(per_seed[0] * (1 - per_seed[0]) / episodes))
    failures = [replace(f, episode=f.episode % episodes, seed=f.episode // episodes) for f in result.failures[:kept]]
    return {"success": float(per_seed.mean()), "stderr": stderr, "per_seed": per_seed.round(4).tolist(),
            "mean_steps": float(result.steps.mean()), "failures": [f.to_dict(names, feasibility) for f in failures]}


def evaluate_policies(task: PolygonTask, classifier, spec: TaskSpec, demos: np.ndarray, config: PolicyEvalConfig,
                      seed: int = 0, methods=METHODS,
                      progress: Callable[[str], None] | None = None) -> tuple[dict, dict[str, RolloutResult]]:
    """The ``policies`` block of ``results.json`` and each method's perturbed rollout
    (its first episodes recorded, for plots)."""
    names = [m.name for m in spec.modes]
    feasibility = spec.feasibility_matrix()
    seeds = [seed * 1000 + s for s in range(config.seeds)]
    block, perturbed_runs = {}, {}
    for name in methods:
        if progress:
            progress(name)
        started = time.perf_counter()
        policy = make_policy(name, classifier, spec, demos, task, seeds, config)
        trained = time.perf_counter()
        plain = run_episodes(task, policy, classifier, config, seed, len(seeds), perturb=False)
        pushed = run_episodes(task, policy, classifier, config, seed, len(seeds), perturb=True,
                              record=config.episodes)
        a, b = (summarise(r, len(seeds), names, feasibility, config.failures_kept) for r in (plain, pushed))
        block[name] = {"success": a["success"], "success_perturbed": b["success"], "stderr": a["stderr"],
                       "stderr_perturbed": b["stderr"], "episodes": config.episodes, "seeds": len(seeds),
                       "per_seed": a["per_seed"], "per_seed_perturbed": b["per_seed"],
                       "mean_steps": a["mean_steps"], "mean_steps_perturbed": b["mean_steps"],
                       "failures": a["failures"], "failures_perturbed": b["failures"],
                       "train_seconds": trained - started, "rollout_seconds": time.perf_counter() - trained}
        perturbed_runs[name] = pushed
    return block, perturbed_runs


def evaluate_and_plot_policies(task: PolygonTask, classifier, spec: TaskSpec, demos, config: PolicyEvalConfig,
                               seed: int, out: Path, progress: Callable[[str], None] | None = None) -> dict:
    """The ``policies`` block of ``results.json``, with plots of the success rates and of
    each method's first failing perturbed episode (or its first episode, when none failed)."""
    from modeground import plots

    block, runs = evaluate_policies(task, classifier, spec, demos.states, config, seed, progress=progress)
    plots.plot_policy_success(block, out / "policies.png")
    _, _, grid = task.grid()
    predicted_map = classifier.predict(grid)
    for name, run in runs.items():
        failed = [f.episode for f in run.failures if f.episode < len(run.trajectories)]  # recorded ones
        plot_rollout_episode(task, classifier, spec, run, failed[0] if failed else 0, out / f"episode_{name}.png",
                             predicted_map, name)
    return block


def plot_rollout_episode(task: PolygonTask, classifier, spec: TaskSpec, run: RolloutResult, episode: int,
                         path: str | Path, predicted_map: np.ndarray, policy: str) -> None:
    """Recorded episode ``episode`` of ``run`` over the classifier's map, titled with its
    failure's explanation (or its success)."""
    from modeground.domains.nav import plots

    failure = next((f for f in run.failures if f.episode == episode), None)
    states = run.trajectories[episode, : run.lengths[episode]]
    title = failure.text([m.name for m in spec.modes], spec.feasibility_matrix()) if failure \
        else f"{policy}: episode {episode} reached the goal"
    step = failure.step if failure and not failure.timeout else None
    plots.plot_episode(task, states, classifier.predict(states), path, title, step, predicted_map)
