"""The paper's Table 3 on robosuite: BC and GLiDE+BC (per-mode BC, pseudo-attractors, the
run-time mode monitor with replanning), clean, under the authors' pushes and gripper
openings, and after a drop mid-transport (:mod:`.disturbances`).

Both policies train on the same scripted demonstrations, made for them and not shared
with the grounding (their placements come from attempts ``POLICY_DEMO_ATTEMPTS`` on);
GLiDE+BC reads the run's learned classifier only. Episode e is the same episode for every
method, setting and policy seed (its placement and its disturbances: a paired
comparison). Each (method, setting) cell is written to ``policies/`` in the run folder
when it is done (in a folder named by the settings' hash), so a rerun goes on from the
next cell and a rerun with other policy settings starts a folder of its own.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from modeground.domains.robosuite.disturbances import SETTINGS, DisturbanceConfig, EpisodeDraw, draw_episodes
from modeground.domains.robosuite.rollout import EpisodeRecord, explain, run_episode
from modeground.domains.robosuite.tasks import get_task
from modeground.errors import InputError
from modeground.execute import Executor, chunks
from modeground.io import json_form, read_json, write_json_atomic
from modeground.llm.planner import LLMConfig
from modeground.llm.replan import Replanner
from modeground.metrics import wilson_interval
from modeground.policies.action_bc import ActionBC, ActionBCConfig, AttractorSpace, ModeActionBC

METHODS = ("bc", "glide_bc")
ATTRACTORS = ("goal", "eef")
POLICY_DEMO_ATTEMPTS = 50_000


@dataclass(frozen=True)
class PolicySettings:
    """``demos``: scripted demonstrations both policies train on; ``episodes`` per setting
    and policy seed, ``seeds`` training seeds, ``horizon`` steps at most; ``attractors``:
    each mode's attractor at the plan's goal feature for that mode (``goal``) or at the
    end-effector position (``eef``, the authors'); ``replan``: a setback asks the LLM which
    mode to resume (else the classifier's mode is resumed)."""

    demos: int = 100
    episodes: int = 50
    seeds: int = 3
    horizon: int = 400
    attractors: str = "goal"
    replan: bool = True
    failures_kept: int = 10
    episodes_per_part: int = 5
    model: ActionBCConfig = field(default_factory=ActionBCConfig)
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)

    def __post_init__(self) -> None:
        if self.attractors not in ATTRACTORS:
            raise InputError(f"option '--attractors' is {self.attractors!r}; expected one of {', '.join(ATTRACTORS)}")

    @classmethod
    def for_task(cls, task: str, conditioning: str | None = None, chunk: int | None = None,
                 **fields) -> PolicySettings:
        """The settings ``fields`` for ``task`` (:meth:`with_task_model`)."""
        return cls(**fields).with_task_model(task, conditioning, chunk)

    def with_task_model(self, task: str, conditioning: str | None = None, chunk: int | None = None) -> PolicySettings:
        """These settings with GLiDE+BC reading the mode as ``conditioning`` says and both
        policies predicting ``chunk`` commands per step, each by default as ``task`` does
        (``ManipulationTask.policy_conditioning``, ``policy_chunk``)."""
        defaults = get_task(task)
        return replace(self, model=replace(self.model, conditioning=conditioning or defaults.policy_conditioning,
                                           chunk=chunk or defaults.policy_chunk))


def attractor_space(task, feature_names: tuple[str, ...], goals: tuple[str, ...], kind: str) -> AttractorSpace:
    """Per mode, the columns of its attractor point and how the point moves with the hand:
    ``eef``: the hand's position; ``goal``: the mode's goal feature where it is a position
    the hand moves (with it: the hand, the held object; against it: an offset to the hand),
    none where it is not (an orientation, the gripper, a fixed peg)."""
    columns, signs = [], []
    for goal in goals:
        name = "robot0_eef_pos" if kind == "eef" else goal
        static = task.target is not None and name == f"{task.target}_pos"
        if f"{name}[0]" not in feature_names or not name.endswith("_pos") or static:
            columns.append(())
            signs.append(0.0)
            continue
        columns.append(tuple(feature_names.index(f"{name}[{i}]") for i in range(3)))
        signs.append(-1.0 if name.endswith("_to_robot0_eef_pos") else 1.0)
    return AttractorSpace(tuple(columns), tuple(signs), (0, 1, 2))


class Observer:
    """The state in words, for the replanning prompt: the fingers, and the object's height
    above the table and distance from the hand (to the centimetre)."""

    def __init__(self, task, feature_names: tuple[str, ...], table_z: float):
        o = task.object
        self.z = feature_names.index(f"{o}_pos[2]")
        self.offset = [feature_names.index(f"{o}_to_robot0_eef_pos[{i}]") for i in range(3)]
        self.gripper = feature_names.index("gripper_state")
        self.name, self.table_z = o, table_z

    def __call__(self, state: np.ndarray) -> str:
        # the opening alone does not say open or closed: fingers closed on a cube are as far apart
        # as half-open ones
        return (f"the gripper's fingers are {float(state[self.gripper]):.2f} m apart; the {self.name} is "
                f"{state[self.z] - self.table_z:.2f} m above the table and "
                f"{np.linalg.norm(state[self.offset]):.2f} m from the gripper")


def policy_demonstrations(domain, count: int, seed: int, executor: Executor) -> list:
    """``count`` successful scripted demonstrations from attempts ``POLICY_DEMO_ATTEMPTS`` on,
    made in the worker pool (attempt k's placement depends on k alone)."""
    demos, next_attempt = [], 0
    while len(demos) < count:
        batch = [(seed, POLICY_DEMO_ATTEMPTS + next_attempt + i) for i in range(int(1.2 * (count - len(demos))) + 2)]
        next_attempt += len(batch)
        for part in executor.run(_scripted_part, domain, chunks(batch, 5)):
            demos += [e for e in part if e.success]
        if next_attempt > 3 * count + 10:
            raise InputError(f"the scripted {domain.task.name} demonstrator succeeded {len(demos)} times in "
                             f"{next_attempt} attempts")
    return demos[:count]


def _scripted_part(domain, attempts: list[tuple[int, int]]) -> list:
    return [domain.scripted_attempt(seed, attempt) for seed, attempt in attempts]


def make_policies(domain, grounding, spec, demos: list, settings: PolicySettings, seed: int, llm: LLMConfig,
                  methods: tuple[str, ...] = METHODS) -> dict:
    """``methods`` trained on ``demos``, one network per policy seed (``seed * 1000 + s``)."""
    states, actions = [d.features for d in demos], [d.actions for d in demos]
    seeds = [seed * 1000 + s for s in range(settings.seeds)]
    policies = {}
    if "bc" in methods:
        policies["bc"] = ActionBC(states, actions, seeds, settings.model)
    if "glide_bc" in methods:
        space = attractor_space(domain.task, domain.feature_names,
                                spec.goals or ("robot0_eef_pos",) * spec.num_modes, settings.attractors)
        replanner = Replanner(spec, llm, Observer(domain.task, domain.feature_names, domain.sim.scene.table_z)) \
            if settings.replan else None
        policies["glide_bc"] = ModeActionBC(grounding.predict, spec.feasibility_matrix(), states, actions, space,
                                            seeds, settings.model, replanner)
    return policies


@dataclass
class RolloutJob:
    """What a worker needs to play episodes: the trained policies by method, and what
    explains a failure."""

    domain: object
    policies: dict
    settings: PolicySettings
    predict: object
    feasibility: np.ndarray
    names: list[str]


def _rollout_part(job: RolloutJob, items: list[tuple[str, str, int, EpisodeDraw]]) -> list[dict]:
    sim = job.domain.sim
    out = []
    for method, setting, member, draw in items:
        record = run_episode(sim, job.policies[method], method, setting, draw, member, job.settings.horizon,
                             job.settings.disturbances)
        out.append(episode_summary(record, job, sim.scene))
    return out


def episode_summary(record: EpisodeRecord, job: RolloutJob, scene) -> dict:
    summary = {"seed": record.member, "episode": record.index, "success": record.success, "steps": record.steps,
               "dropped": record.dropped, "events": record.events}
    if not record.success:
        summary["failure"] = explain(record, job.domain.task, scene, job.predict, job.feasibility, job.names)
    return summary


def summarise_cell(episodes: list[dict], seeds: int, kept: int) -> dict:
    """One (method, setting): the success rate over every episode with its 95 % Wilson
    interval, per seed, and for the drop setting the recovery rate of the episodes that
    were dropped."""
    success = np.array([e["success"] for e in episodes])
    per_seed = [float(np.mean([e["success"] for e in episodes if e["seed"] == s])) for s in range(seeds)]
    counts: dict[str, int] = {}
    for e in episodes:
        for event in e["events"]:
            counts[event["kind"]] = counts.get(event["kind"], 0) + 1
    cell = {"success": float(success.mean()), "ci95": wilson_interval(int(success.sum()), len(success)),
            "per_seed": per_seed, "mean_steps": float(np.mean([e["steps"] for e in episodes])), "events": counts,
            "failures": [e["failure"] for e in episodes if "failure" in e][:kept]}
    dropped = [e["success"] for e in episodes if e["dropped"]]
    if dropped:
        cell.update(dropped=len(dropped), recovered=int(sum(dropped)), recovery=float(np.mean(dropped)),
                    recovery_ci95=wilson_interval(int(sum(dropped)), len(dropped)))
    return cell


def play_cells(domain, policies: dict, cells: list[tuple[str, str]], settings: PolicySettings, grounding, spec,
               items: list[tuple[int, EpisodeDraw]], executor: Executor, progress=None):
    """Plays ``items`` (policy seed, episode) for each ``(method, setting)`` of ``cells`` in
    one pool (its start-up paid once); yields ``(method, setting, episode summaries,
    seconds)`` as each cell completes, in order (seconds since the previous one: the first
    includes the start-up). ``progress(name, done, total)`` after each part."""
    job = RolloutJob(domain, policies, settings, grounding.predict, spec.feasibility_matrix(),
                     [m.name for m in spec.modes])
    parts = [[(method, setting, member, draw) for member, draw in part]
             for method, setting in cells for part in chunks(items, settings.episodes_per_part)]
    episodes: list[dict] = []
    cell = 0
    clock = time.perf_counter()
    for part in executor.run(_rollout_part, job, parts):
        episodes += part
        method, setting = cells[cell]
        if progress:
            progress(f"{method} {setting}", len(episodes), len(items))
        if len(episodes) == len(items):
            now = time.perf_counter()
            yield method, setting, episodes, now - clock
            episodes, cell, clock = [], cell + 1, now


def evaluate_policies(domain, run, settings: PolicySettings) -> dict:
    """The ``policies`` block of ``results.json`` (and its cells under ``RUN/policies/``)."""
    digest = hashlib.sha256(json.dumps(json_form(asdict(settings)), sort_keys=True).encode()).hexdigest()[:12]
    folder = Path(run.out) / "policies" / digest
    seed = run.config.seed
    demos_file = folder / "demos.hdf5"
    started = time.perf_counter()
    if demos_file.is_file():
        demos = domain.load_records(demos_file)
    else:
        demos = policy_demonstrations(domain, settings.demos, seed, run.executor)
        domain.save_records(demos, demos_file)
    demo_seconds = time.perf_counter() - started
    policies = make_policies(domain, run.grounding, run.spec, demos, settings, seed, run.config.llm)
    trained = time.perf_counter()
    draws = draw_episodes(seed, settings.episodes, settings.horizon, settings.disturbances)
    items = [(member, draw) for member in range(settings.seeds) for draw in draws]
    cell_file = {(m, s): folder / f"{m}_{s}.json" for m in METHODS for s in SETTINGS}
    missing = [cell for cell, path in cell_file.items() if not path.is_file()]
    for method, setting, episodes, seconds in play_cells(domain, policies, missing, settings, run.grounding,
                                                         run.spec, items, run.executor, run.progress):
        write_json_atomic(cell_file[method, setting], {**summarise_cell(episodes, settings.seeds,
                                                                        settings.failures_kept),
                                                       "seconds": seconds,
                                                       "total_steps": int(sum(e["steps"] for e in episodes))})
    cells = {m: {s: read_json(cell_file[m, s]) for s in SETTINGS} for m in METHODS}
    steps = sum(c["total_steps"] for m in METHODS for c in cells[m].values())
    rollout_seconds = sum(c["seconds"] for m in METHODS for c in cells[m].values())
    block = {m: method_block(cells[m], settings) for m in METHODS}
    block["drop_recovery"] = {m: block[m]["drop_recovery"] for m in METHODS}
    block.update(demos=len(demos), demo_steps=int(sum(len(d) for d in demos)), horizon=settings.horizon,
                 demo_seconds=demo_seconds, train_seconds=trained - started - demo_seconds,
                 rollout_seconds=rollout_seconds, rollout_steps=steps,
                 steps_per_second=steps / rollout_seconds if rollout_seconds else None,
                 glide_bc_demo_steps_per_mode=policies["glide_bc"].demo_steps, cells=str(folder))
    return block


def render_episode(domain, policy, method: str, setting: str, settings: PolicySettings, grounding,
                   draw: EpisodeDraw, member: int, path: Path) -> EpisodeRecord:
    """Plays one episode again in a rendering simulator of this process (episodes do not
    depend on what ran before, so it is the episode the pool played) and writes its video."""
    from modeground.domains.robosuite.modes import current_modes
    from modeground.domains.robosuite.sim import ManipulationSim
    from modeground.domains.robosuite.video import with_mode_bars, write_video

    sim = ManipulationSim(domain.task, rendering=True)
    frames: list[np.ndarray] = []
    record = run_episode(sim, policy, method, setting, draw, member, settings.horizon, settings.disturbances, frames)
    if not frames:
        raise InputError(f"episode {draw.index} has no steps to show")
    true = current_modes(domain.task, sim.scene, record.contact, record.object_pos)
    write_video(path, with_mode_bars(frames, grounding.predict(record.features), true, grounding.spec.num_modes))
    return record


def method_block(cells: dict[str, dict], settings: PolicySettings) -> dict:
    """The 2D schema (``success``, ``success_perturbed``, intervals, ``episodes``) plus the drop."""
    clean, pushed, drop = cells["clean"], cells["perturbed"], cells["drop"]
    return {"success": clean["success"], "success_ci95": clean["ci95"],
            "success_perturbed": pushed["success"], "success_perturbed_ci95": pushed["ci95"],
            "success_drop": drop["success"], "success_drop_ci95": drop["ci95"],
            "drop_recovery": drop.get("recovery"), "drop_recovery_ci95": drop.get("recovery_ci95"),
            "dropped": drop.get("dropped", 0), "episodes": settings.episodes, "seeds": settings.seeds,
            "per_seed": clean["per_seed"], "per_seed_perturbed": pushed["per_seed"], "per_seed_drop": drop["per_seed"],
            "mean_steps": clean["mean_steps"], "mean_steps_perturbed": pushed["mean_steps"],
            "events_perturbed": pushed["events"], "events_drop": drop["events"],
            "failures": clean["failures"], "failures_perturbed": pushed["failures"], "failures_drop": drop["failures"]}
