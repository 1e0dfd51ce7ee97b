"""Many replays in a pool of simulator processes, streamed to disk and resumable.

Replays run one per job in ``workers`` processes (each holds one simulator). Results come
back in plan order and are written in parts of ``chunk`` replays, each part atomically,
under ``<out>.parts/``; a rerun skips the parts already there. When all are done, they are
merged into ``out`` and the parts removed, so an interrupted and an uninterrupted
generation with the same seed give the same file.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import shutil
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from modeground.domains.robosuite.dataset import episode_to_trajectory, trajectory_to_episode
from modeground.domains.robosuite.episode import Episode
from modeground.domains.robosuite.replay import Path as ReplayPath
from modeground.domains.robosuite.replay import Perturbation, ReplayConfig, plan_replays, replay
from modeground.domains.robosuite.sim import ManipulationSim
from modeground.domains.robosuite.tasks import ManipulationTask, get_task
from modeground.errors import InputError
from modeground.io import json_form, read_json, write_json_atomic
from modeground.domains.robosuite.robomimic import read_trajectories, write_trajectories

PART_SIZE = 16  # replays per part file
_worker_sim: ManipulationSim | None = None


def _init_worker(task_name: str) -> None:
    global _worker_sim
    _worker_sim = ManipulationSim(get_task(task_name))


def _run_one(job: tuple[ReplayPath, Perturbation, ReplayConfig]) -> Episode:
    return replay(_worker_sim, *job)


def _results(sim: ManipulationSim, jobs: list, workers: int) -> Iterator[Episode]:
    """Replays in plan order: in this process with ``sim`` for one worker, else in a pool."""
    if workers <= 1:
        yield from (replay(sim, *job) for job in jobs)
        return
    context = multiprocessing.get_context("spawn")  # a fresh interpreter: no torch or MuJoCo state forked
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                             initargs=(sim.task.name,)) as pool:
        yield from pool.map(_run_one, jobs)


def _fingerprint(task: ManipulationTask, paths: list[ReplayPath], plan: list[tuple[int, Perturbation]],
                 config: ReplayConfig, chunk: int) -> dict:
    digest, planned = hashlib.sha256(), hashlib.sha256()
    for path in paths:
        digest.update(np.ascontiguousarray(path.pos).tobytes())
        digest.update(np.ascontiguousarray(path.start_state).tobytes())
    planned.update(json.dumps([[d, p.to_dict()] for d, p in plan]).encode())
    return {"task": task.name, "count": len(plan), "chunk": chunk, "config": json_form(config),
            "demos_sha256": digest.hexdigest(), "plan_sha256": planned.hexdigest()}


def generate_replays(sim: ManipulationSim, demos: list[Episode], out: str | Path, count: int,
                     config: ReplayConfig, workers: int = 2, chunk: int = PART_SIZE,
                     progress: Callable[[Episode], None] | None = None) -> list[Episode]:
    """Writes ``count`` labelled replays of ``demos`` to ``out`` (robomimic layout) and
    returns them. ``sim`` (this process's simulator of the task) gives the scene and the
    model file; ``progress`` is called once per finished replay, resumed ones included."""
    paths = [ReplayPath.of(sim.task, d) for d in demos]
    plan = plan_replays(paths, count, sim.scene.table_z, config)
    return replay_plan(sim, paths, plan, out, config, workers, chunk, progress)


def replay_plan(sim: ManipulationSim, paths: list[ReplayPath], plan: list[tuple[int, Perturbation]],
                out: str | Path, config: ReplayConfig, workers: int = 2, chunk: int = PART_SIZE,
                progress: Callable[[Episode], None] | None = None) -> list[Episode]:
    """Replays each ``(path index, perturbation)`` of ``plan`` as :func:`generate_replays` does."""
    task, out, count = sim.task, Path(out), len(plan)
    parts = out.with_name(out.name + ".parts")
    parts.mkdir(parents=True, exist_ok=True)
    fingerprint = _fingerprint(task, paths, plan, config, chunk)
    manifest = parts / "manifest.json"
    if manifest.is_file() and read_json(manifest) != fingerprint:
        raise InputError("unfinished replays made with other settings are here; remove the folder or rerun "
                         "with the same settings", str(parts))
    write_json_atomic(manifest, fingerprint)
    part_of = lambda start: parts / f"part_{start // chunk:05d}.hdf5"
    done: dict[int, list[Episode]] = {}
    for start in range(0, count, chunk):
        if part_of(start).is_file():
            done[start] = [trajectory_to_episode(task, t) for t in read_trajectories(part_of(start))[0]]
            for episode in done[start]:
                progress and progress(episode)
    missing = [s for s in range(0, count, chunk) if s not in done]
    model_file = sim.model_xml()
    results = _results(sim, [(paths[d], p, config) for s in missing for d, p in plan[s:s + chunk]], workers)
    for start in missing:
        batch = []
        for _ in range(min(chunk, count - start)):
            batch.append(next(results))
            progress and progress(batch[-1])
        write_trajectories(part_of(start), [episode_to_trajectory(task, e, model_file) for e in batch],
                           sim.env_args())
        done[start] = batch
    episodes = [e for start in sorted(done) for e in done[start]]
    write_trajectories(out, [episode_to_trajectory(task, e, model_file) for e in episodes], sim.env_args())
    shutil.rmtree(parts)
    return episodes
