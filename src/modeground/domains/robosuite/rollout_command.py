"""What ``modeground rollout robosuite`` does with a run folder: read its task, spec and
grounding, train the policy on its policy demonstrations (made when the run has none), play
the episodes in the pool and, for one, write a video."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from modeground.domains.robosuite.disturbances import SETTINGS, draw_episodes
from modeground.domains.robosuite.domain import RobosuiteDomain, RobosuiteSettings
from modeground.domains.robosuite.policies import (
    METHODS,
    PolicySettings,
    make_policies,
    play_cells,
    policy_demonstrations,
    render_episode,
    summarise_cell,
)
from modeground.errors import InputError
from modeground.execute import Executor
from modeground.grounding.fit import Grounding, load_grounding
from modeground.io import read_json
from modeground.llm.planner import LLMConfig
from modeground.spec import TaskSpec


@dataclass(frozen=True)
class PolicyRun:
    """What a ``run robosuite`` folder gives the policies: its task, the domain, the plan,
    the learned grounding, the run's seed and LLM settings."""

    folder: Path
    task: str
    domain: RobosuiteDomain
    spec: TaskSpec
    grounding: Grounding
    seed: int
    llm: LLMConfig


def read_policy_run(run: Path) -> PolicyRun:
    """A ``run robosuite --observations state`` folder, or a clear error naming what is wrong."""
    config_path = Path(run) / "config.json"
    if not config_path.is_file():
        raise InputError("no config.json here; expected a folder written by 'modeground run robosuite'", str(run))
    config = read_json(config_path)
    if config.get("domain") != "robosuite":
        raise InputError(f"field 'domain' is {config.get('domain')!r}; expected a 'run robosuite' folder",
                         str(config_path))
    observations = config["domain_settings"].get("observations", "state")
    if observations != "state":
        raise InputError(f"this run's grounding reads {observations}s, and the policies' mode monitor reads a state "
                         "classifier at run time; roll out a 'run robosuite --observations state' folder",
                         str(config_path))
    task = config["domain_settings"]["task"]
    domain = RobosuiteDomain(RobosuiteSettings.for_task(task))
    spec = TaskSpec.load(Path(run) / "spec.json")
    grounding = load_grounding(Path(run) / "model", domain.feature_names, spec)
    llm = LLMConfig(**config["llm"]) if isinstance(config.get("llm"), dict) else LLMConfig()
    return PolicyRun(Path(run), task, domain, spec, grounding, int(config["seed"]), llm)


def play_cell(run: PolicyRun, policies: dict, method: str, setting: str, settings: PolicySettings,
              executor: Executor) -> tuple[list[dict], list]:
    """``settings.episodes`` x ``settings.seeds`` episodes of ``method`` under ``setting`` in
    the pool: their summaries, and the episode draws they played."""
    draws = draw_episodes(run.seed, settings.episodes, settings.horizon, settings.disturbances)
    items = [(member, draw) for member in range(settings.seeds) for draw in draws]
    [(_, _, episodes, _)] = list(play_cells(run.domain, policies, [(method, setting)], settings, run.grounding,
                                            run.spec, items, executor))
    return episodes, draws


def rollout_run(run: Path, method: str, setting: str, settings: PolicySettings, executor: Executor,
                video: Path | None = None, video_episode: int = 0, conditioning: str | None = None,
                chunk: int | None = None) -> dict:
    """``settings`` with GLiDE+BC's ``conditioning`` and the policies' ``chunk`` (default:
    the run's task's)."""
    if method not in METHODS:
        raise InputError(f"option '--policy' is {method!r}; expected one of {', '.join(METHODS)}")
    if setting not in SETTINGS:
        raise InputError(f"option '--setting' is {setting!r}; expected one of {', '.join(SETTINGS)}")
    if video is not None and not 0 <= video_episode < settings.episodes:
        raise InputError(f"option '--video-episode' is {video_episode}; expected 0..{settings.episodes - 1}")
    folder = read_policy_run(run)
    settings = settings.with_task_model(folder.task, conditioning, chunk)
    demos = _policy_demos(folder.domain, folder.folder, settings, folder.seed, executor)
    policies = make_policies(folder.domain, folder.grounding, folder.spec, demos, settings, folder.seed, folder.llm,
                             (method,))
    episodes, draws = play_cell(folder, policies, method, setting, settings, executor)
    report = {"policy": method, "setting": setting, "episodes": settings.episodes, "seeds": settings.seeds,
              "seed": folder.seed, **summarise_cell(episodes, settings.seeds, settings.failures_kept),
              "episode_results": episodes}
    if video is not None:
        render_episode(folder.domain, policies[method], method, setting, settings, folder.grounding,
                       draws[video_episode], 0, video)
        report["video"] = str(video)
    return report


def _policy_demos(domain, run: Path, settings: PolicySettings, seed: int, executor: Executor) -> list:
    """The run's policy demonstrations, when 'run --policies' made as many; else new ones."""
    for path in sorted((run / "policies").glob("*/demos.hdf5")):
        demos = domain.load_records(path)
        if len(demos) == settings.demos:
            return demos
    return policy_demonstrations(domain, settings.demos, seed, executor)
