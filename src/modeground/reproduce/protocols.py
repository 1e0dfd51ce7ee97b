"""The protocols of record, frozen: which runs each of the paper's results takes, with
which settings (docs/reproduce.md states them in words).

- **Table 1** (2D policies): the generated 3-, 4- and 5-mode tasks of seeds 0-4, ``run
  nav``'s defaults, BC, GLiDE+BC and GLiDE+Planning for 1000 episodes x 10 policy seeds,
  clean and perturbed.
- **Fig. 4** (2D ablations and baselines): the 5-mode runs' ablations (no counterfactual
  data, a wrong feasibility matrix, no prediction losses, k-means++); the paper's figure
  is of a 5-mode task.
- **Table 2** (robosuite grounding): Can, Lift and Square, seeds 0-9, ``run robosuite``'s
  defaults with every ablation and k-means++, scored on the 10 training demonstrations
  (the paper's measure) and on 20 held-out demonstrations that no replay came from; and
  per task and seed a run of the paper's configuration exactly: its losses only (no
  outcome loss), psi of the state change alone, no push releases, one restart, no
  initial-mode prior, on the same demonstrations and replays.
- **Table 3** (robosuite policies): the seed-0 runs of Table 2 with BC and GLiDE+BC (100
  policy demonstrations, 50 episodes x 3 policy seeds per setting: clean, perturbed, a
  drop).

The 2D runs serve Table 1 and Fig. 4 at once, and a robosuite seed-0 run Table 2 and
Table 3, so each is made once. ``quick`` protocols are small versions of the same runs
(one task, one seed, few replays and epochs) for a smoke test in minutes; their numbers
are not results.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

from modeground.config import ReplayBudget, RunConfig
from modeground.domain import Domain

TARGETS = ("table1", "fig4", "table2", "table3")
NAV_MODES = (3, 4, 5)
NAV_SEEDS = tuple(range(5))
FIG4_MODES = 5
ROBOSUITE_TASKS = ("can", "lift", "square")
ROBOSUITE_SEEDS = tuple(range(10))
HELDOUT_DEMOS = 20


@dataclass(frozen=True)
class PlannedRun:
    """One run folder ``key`` of a protocol: ``make()`` gives its domain and settings;
    ``needs``: the ``results.json`` keys a finished run must hold to be taken as it is
    (else the run is continued, which adds them); ``shares``: a run whose demonstrations
    and replays this one reads (the same draws: copied before it starts)."""

    key: str
    make: Callable[[], tuple[Domain, RunConfig]]
    needs: tuple[str, ...] = ()
    shares: str | None = None


def nav_key(modes: int, seed: int) -> str:
    return f"nav_{modes}_{seed}"


def robosuite_key(task: str, seed: int, paper: bool = False) -> str:
    return f"robosuite_{task}_{seed}" + ("_paper" if paper else "")


def nav_runs(quick: bool) -> list[PlannedRun]:
    """Table 1's and Fig. 4's runs: policies in each, every ablation in those Fig. 4 reads
    (the 5-mode tasks; quick: its one task)."""
    cells = [(3, 0)] if quick else [(k, s) for k in NAV_MODES for s in NAV_SEEDS]
    return [PlannedRun(nav_key(k, s), _nav_maker(k, s, quick, ablations=quick or k == FIG4_MODES),
                       needs=("policies", "ablations") if quick or k == FIG4_MODES else ("policies",))
            for k, s in cells]


def _nav_maker(modes: int, seed: int, quick: bool, ablations: bool):
    def make():
        from modeground.domains.nav.domain import NavDomain, NavSettings
        from modeground.domains.nav.generator import generate_task

        settings = NavSettings(policies=True)
        if quick:
            settings = replace(settings, policy=replace(settings.policy, episodes=20, seeds=2))
        domain = NavDomain(generate_task(modes, seed), settings)
        config = replace(NavDomain.run_config(seed), ablations=tuple(domain.ablations) if ablations else ())
        return domain, (_quick_nav(config) if quick else config)
    return make


def _quick_nav(config: RunConfig) -> RunConfig:
    budget = ReplayBudget(successes=150, failures=150)
    train = replace(config.train, hypotheses=2, race_epochs=2, epochs=6, anneal_epochs=2, warmup_epochs=1,
                    min_updates=0)
    return replace(config, demos=4, replays=budget, test=ReplayBudget(successes=30, failures=30),
                   probes=replace(config.probes, rounds=0), train=train)


def robosuite_runs(quick: bool, policies_only: bool = False) -> list[PlannedRun]:
    """Table 2's runs (each default run and its paper-configuration twin); with
    ``policies_only``, Table 3's: the seed-0 default runs. Seed 0's default runs always
    carry the policies, so that Table 2 and Table 3 read one folder."""
    tasks, seeds = (("lift",), (0,)) if quick else (ROBOSUITE_TASKS, ROBOSUITE_SEEDS)
    runs = []
    for task in tasks:
        for seed in seeds if not policies_only else (0,):
            needs = ("heldout_mode_accuracy", "ablations") + (("policies",) if seed == 0 else ())
            runs.append(PlannedRun(robosuite_key(task, seed), _robosuite_maker(task, seed, quick), needs))
            if not policies_only:
                runs.append(PlannedRun(robosuite_key(task, seed, paper=True),
                                       _robosuite_maker(task, seed, quick, paper=True), ("heldout_mode_accuracy",),
                                       shares=robosuite_key(task, seed)))
    return runs


def _robosuite_maker(task: str, seed: int, quick: bool, paper: bool = False):
    def make():
        from modeground.domains.robosuite.domain import RobosuiteDomain, RobosuiteSettings
        from modeground.domains.robosuite.policies import PolicySettings

        push = 0 if paper else None
        policy = PolicySettings.for_task(task, **(dict(demos=10, episodes=4, seeds=1, horizon=150) if quick else {}))
        settings = RobosuiteSettings.for_task(task, push_releases=push, policies=seed == 0 and not paper,
                                              policy=policy)
        config = RobosuiteDomain.run_config(task, seed, push_releases=push)
        config = replace(config, heldout_demos=2 if quick else HELDOUT_DEMOS)
        if paper:
            config = replace(config, ablations=(), train=paper_training(config.train))
        if quick:
            train = replace(config.train, hypotheses=2, race_epochs=2, epochs=6, anneal_epochs=2, warmup_epochs=1,
                            restarts=1)
            config = replace(config, demos=3, replays=ReplayBudget(count=16), train=train,
                             ablations=() if paper else ("no_outcome_loss", "kmeans"))
        return RobosuiteDomain(settings), config
    return make


def paper_training(train):
    """The paper's configuration of the manipulation training: its losses only (no outcome
    loss), psi of the state change alone, one restart, no initial-mode prior."""
    weights = replace(train.weights, outcome=0.0, initial_mode_prior=0.0)
    return replace(train, weights=weights, dynamics_sees_state=False, restarts=1)


def planned_runs(target: str, quick: bool) -> list[PlannedRun]:
    """The runs ``target`` reads."""
    if target in ("table1", "fig4"):
        return nav_runs(quick)
    if target == "table2":
        return robosuite_runs(quick)
    return robosuite_runs(quick, policies_only=True)
