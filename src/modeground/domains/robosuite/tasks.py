"""The three manipulation tasks: what robosuite calls them and what the features call them."""

from __future__ import annotations

from dataclasses import dataclass

from modeground.errors import InputError


@dataclass(frozen=True)
class ManipulationTask:
    """``object`` and ``target`` are the names the features use (``cube_pos``, ``peg_pos``);
    ``num_modes`` is the number of ground-truth modes of the paper's appendix;
    ``push_releases`` the ``push+release`` replays per demonstration that ``modeground run
    robosuite`` makes by default (``probes.plan_push_releases``). They are for a task whose
    last mode has something other than the hand hold the object (Square's peg): there,
    letting go while pushed aside succeeds only in that mode. On Can and Lift nothing
    holds the object but the hand and the bin or table, and they shift the grounding
    (history/manipulation-measurements.md, "Push releases on by default for Square").
    ``drop_lift``: how far the held object is lifted when the drop experiment lets it go
    (Lift's: below its success height, 4 cm over the table). ``policy_conditioning``: how
    GLiDE+BC's policy reads the mode by default (``ActionBCConfig.conditioning``), chosen on
    development seed 100 (docs/robosuite.md): one network with the mode as an input on
    Lift, one network per mode on Can; Square, where no policy succeeds yet, keeps the
    paper's per-mode networks. ``policy_chunk``: the commands both policies predict per
    step (``ActionBCConfig.chunk``), chosen on the same seed: 5 on Can and Square, where it
    more than doubles BC's clean success on Square, and 1 (the next command only) on
    Lift, where chunks lose grasps."""

    name: str
    env_name: str
    description: str
    object: str
    num_modes: int
    target: str | None = None
    push_releases: int = 0
    drop_lift: float = 0.05
    policy_conditioning: str = "split"
    policy_chunk: int = 1

    @property
    def features(self) -> tuple[tuple[str, int], ...]:
        """``(name, width)`` of every feature, in column order."""
        o = self.object
        out = [(f"{o}_pos", 3), (f"{o}_quat", 4), (f"{o}_to_robot0_eef_pos", 3), (f"{o}_to_robot0_eef_quat", 4)]
        if self.target:
            out += [(f"{self.target}_pos", 3), (f"{self.target}_to_robot0_eef_pos", 3)]
        return (*out, ("robot0_eef_pos", 3), ("robot0_eef_quat", 4), ("gripper_state", 1))

    @property
    def feature_names(self) -> tuple[str, ...]:
        """One name per column: ``name`` for a scalar, ``name[i]`` for a vector's entries."""
        return tuple(name if width == 1 else f"{name}[{i}]" for name, width in self.features for i in range(width))


TASKS = {
    "lift": ManipulationTask("lift", "Lift", "lift the cube from the table", "cube", 3, drop_lift=0.01,
                             policy_conditioning="input"),
    "can": ManipulationTask("can", "PickPlaceCan", "move the can from tray 1 to tray 2", "can", 3, drop_lift=0.10,
                            policy_chunk=5),
    "square": ManipulationTask("square", "NutAssemblySquare", "fit the square nut onto the square peg",
                               "nut", 4, target="peg", push_releases=8, policy_chunk=5),
}


def get_task(name: str) -> ManipulationTask:
    if name not in TASKS:
        raise InputError(f"unknown manipulation task {name!r}; expected one of {', '.join(TASKS)}")
    return TASKS[name]


def task_of_env(env_name: str) -> ManipulationTask:
    """The task of a robosuite environment name, as robomimic files store it in ``env_args``."""
    for task in TASKS.values():
        if task.env_name == env_name:
            return task
    raise InputError(f"environment {env_name!r} is none of {', '.join(t.env_name for t in TASKS.values())}")
