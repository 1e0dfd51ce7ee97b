"""The Meta-World tasks modeground knows: what Meta-World calls them and what the features call them."""

from __future__ import annotations

from dataclasses import dataclass

from modeground.errors import InputError


@dataclass(frozen=True)
class MetaWorldTask:
    """``objects``: the names the features give Meta-World's observed objects, in the
    observation's order (its first and second object slots); ``goal``: the name of the
    goal position it observes (None where the goal is fixed and adds nothing);
    ``grasped``: the body the gripper takes hold of, as Meta-World's model names it;
    ``policy``: the expert policy's class in ``metaworld.policies``; ``num_modes``: the
    ground-truth modes of :mod:`.modes`; ``motion_onsets``: whether ``run metaworld``'s
    outcome loss learns where impulses succeed by default (:class:`.domain.MetaWorldSettings`;
    on for hammer, where an open hand knocks the hammer aside: chosen on the development
    seeds 100 and 101, docs/metaworld.md); ``stop_probes``: its run's probe rounds also stop
    the hand around the change into the last mode, whose outcomes the outcome loss learns
    (on for assembly, whose aligned and lowered modes no other label parts, and for
    pick-place, whose goal mode otherwise began early: development seeds 100-104,
    docs/metaworld.md)."""

    name: str
    description: str
    objects: tuple[str, ...]
    goal: str | None
    grasped: str
    policy: str
    num_modes: int
    motion_onsets: bool = False
    stop_probes: bool = False

    @property
    def features(self) -> tuple[tuple[str, int], ...]:
        """``(name, width)`` of every feature, in column order."""
        out = [(f"{o}{suffix}", 3) for o in self.objects for suffix in ("_pos", "_to_robot0_eef_pos")]
        if self.goal:
            out += [(f"{self.goal}_pos", 3), (f"{self.goal}_to_robot0_eef_pos", 3)]
        return (*out, ("robot0_eef_pos", 3), ("gripper_state", 1))

    @property
    def feature_names(self) -> tuple[str, ...]:
        """One name per column: ``name`` for a scalar, ``name[i]`` for a vector's entries."""
        return tuple(name if width == 1 else f"{name}[{i}]" for name, width in self.features for i in range(width))


TASKS = {
    "pick-place-v3": MetaWorldTask("pick-place-v3", "pick up the puck and place it at the goal", ("puck",),
                                   "goal", "obj", "SawyerPickPlaceV3Policy", 3, stop_probes=True),
    "assembly-v3": MetaWorldTask("assembly-v3", "pick up the round nut by its handle and fit it onto the peg",
                                 ("nut",), "peg", "asmbly_peg", "SawyerAssemblyV3Policy", 4, stop_probes=True),
    "hammer-v3": MetaWorldTask("hammer-v3", "pick up the hammer and drive the nail into the wall with it",
                               ("hammer", "nail"), None, "hammer", "SawyerHammerV3Policy", 3,
                               motion_onsets=True),
}


def get_task(name: str) -> MetaWorldTask:
    if name not in TASKS:
        raise InputError(f"unknown Meta-World task {name!r}; expected one of {', '.join(TASKS)}")
    return TASKS[name]
