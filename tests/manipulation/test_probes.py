"""Planned perturbations: push releases, release probes, and what a release is."""

from __future__ import annotations

import numpy as np

from modeground.domains.robosuite.episode import Episode
from modeground.manipulation.paths import (
    Path,
    Perturbation,
    ReplayConfig,
    perturbation_span,
    pick_uncertain,
    plan_replays,
    release_onset,
)
from modeground.manipulation.probes import ProbeConfig, plan_push_releases, plan_release_probes


def _toggled(gripper: list[float], **perturbation) -> Episode:
    """An episode whose commands (the last action column) are ``gripper``, toggle included."""
    n = len(gripper)
    actions = np.c_[np.zeros((n, 6)), gripper].astype(np.float32)
    return Episode(np.zeros((n, 2), np.float32), actions, np.zeros((n, 3)), np.zeros(n, bool), np.zeros((n, 3)),
                   True, {"perturbation": perturbation})


def test_release_onset_is_a_toggle_that_lets_go_of_a_gripped_object():
    closed, opened = 1.0, -1.0
    # 12 steps closed, then the toggle opens it for 5 steps (the command sent is "open")
    held = _toggled([opened] * 3 + [closed] * 12 + [opened] * 5 + [closed] * 3,
                    kind="gripper", toggle_start=15, toggle_steps=5)
    assert release_onset(held) == ("gripper release", 15, 20)
    # toggled only 6 steps after the demonstration began closing: nothing was gripped yet
    early = _toggled([opened] * 9 + [closed] * 6 + [opened] * 5, kind="gripper", toggle_start=15, toggle_steps=8)
    assert release_onset(early) == ("", 0, 0)
    # a toggle that closes an open gripper, one mixed with a detour, one after the replay ended
    assert release_onset(_toggled([opened] * 5 + [closed] * 5, kind="gripper", toggle_start=5, toggle_steps=5))[0] == ""
    assert release_onset(_toggled([closed] * 12 + [opened] * 3, kind="detour+gripper", toggle_start=12,
                                  toggle_steps=3))[0] == ""
    assert release_onset(_toggled([closed] * 12, kind="gripper", toggle_start=12, toggle_steps=3))[0] == ""
    assert release_onset(_toggled([closed] * 12)) == ("", 0, 0)  # a demonstration
    # a push+release lets go at its toggle, and must have held from before the push through it
    pushed = _toggled([opened] * 3 + [closed] * 16 + [opened] * 6, kind="push+release", push_began=14,
                      toggle_start=19, toggle_steps=6)
    assert release_onset(pushed) == ("push release", 19, 25)
    assert release_onset(_toggled([opened] * 8 + [closed] * 11 + [opened] * 6, kind="push+release",
                                  push_began=14, toggle_start=19, toggle_steps=6))[0] == ""
    assert release_onset(_toggled([closed] * 12 + [opened] * 8, kind="push+release", push_began=12,
                                  toggle_start=16, toggle_steps=4))[0] == ""  # the peak came after the demo let go


def test_push_release_is_planned_beside_the_path_at_its_own_height():
    steps = 60
    path = Path(np.c_[np.linspace(0, 0.3, steps), np.zeros(steps), np.full(steps, 0.9)],
                      np.repeat(np.eye(3)[None], steps, 0), np.ones(steps), np.zeros(4))
    config = ReplayConfig(kinds=("push+release",))
    plan = plan_replays([path], 50, table_z=0.8, config=config, rng=np.random.default_rng(0))
    for _, p in plan:
        offset = np.subtract(p.point, path.pos[p.start])
        assert p.kind == "push+release" and 1 <= p.start < steps - 2 and p.toggle_start == -1
        assert offset[2] == 0 and config.push_range[0] <= np.hypot(*offset[:2]) <= config.push_range[1]
        assert config.impulse_steps[0] <= p.steps < config.impulse_steps[1]
        assert config.gripper_steps[0] <= p.toggle_steps < config.gripper_steps[1]
    angles = [np.arctan2(p.point[1], p.point[0] - path.pos[p.start, 0]) for _, p in plan]
    assert np.ptp(angles) > np.pi  # every direction


def test_release_probes_sit_around_the_mode_changes_made_while_holding():
    opened, closed = -1.0, 1.0
    gripper = [opened] * 20 + [closed] * 61 + [opened] * 19  # closed at steps 20..80: held from 30
    path = Path(np.zeros((100, 3)), np.tile(np.eye(3), (100, 1, 1)), np.array(gripper), np.zeros(4))
    never = Path(np.zeros((60, 3)), np.tile(np.eye(3), (60, 1, 1)), np.full(60, opened), np.zeros(4))
    modes = np.full((2, 100), 3)  # the second path's steps past its 60 are padding
    modes[0, :10], modes[0, 10:50], modes[0, 50:85] = 0, 1, 2  # the changes at 10 and 85 fall outside the hold
    modes[1, :30], modes[1, 30:60] = 0, 1
    config = ProbeConfig(per_boundary=40, half_width=15)
    plan = plan_release_probes([path, never], modes, config, (5, 30), seed=0)
    assert len(plan) == 40 and {demo for demo, _ in plan} == {0}
    starts = np.array([probe.toggle_start for _, probe in plan])
    assert starts.min() >= 35 and starts.max() <= 65 and len(set(starts)) > 10
    assert all(probe.kind == "gripper" and 5 <= probe.toggle_steps < 30 for _, probe in plan)
    assert plan == plan_release_probes([path, never], modes, config, (5, 30), seed=0)
    assert plan != plan_release_probes([path, never], modes, config, (5, 30), seed=1)
    two_changes = modes.copy()
    two_changes[0, 70:85] = 0  # a second change inside the hold, at 70
    counted = plan_release_probes([path, never], two_changes, ProbeConfig(half_width=5), (5, 30), seed=0, count=7)
    near_70 = sum(probe.toggle_start > 60 for _, probe in counted)
    assert len(counted) == 7 and near_70 in (3, 4)  # a budget's count, shared by the changes
    # a change two steps into the hold: the probes before it are clipped to the hold, and
    # every probe is a release as the outcome loss reads it
    modes[0, :32], modes[0, 32:] = 1, 2
    near_start = plan_release_probes([path], modes[:1], config, (5, 30), seed=2)
    assert min(probe.toggle_start for _, probe in near_start) == 30
    for _, probe in near_start:
        commands = list(gripper)
        commands[probe.toggle_start:probe.toggle_start + probe.toggle_steps] = [opened] * probe.toggle_steps
        replayed = _toggled(commands, kind="gripper", toggle_start=probe.toggle_start, toggle_steps=probe.toggle_steps)
        assert release_onset(replayed)[:2] == ("gripper release", probe.toggle_start)


def test_final_stops_sit_around_the_change_into_the_mode_a_demonstration_ends_in():
    opened, closed = -1.0, 1.0
    path = Path(np.zeros((100, 3)), np.tile(np.eye(3), (100, 1, 1)), np.array([opened] * 20 + [closed] * 80),
                np.zeros(4))
    modes = np.zeros((1, 100), dtype=int)
    modes[0, 40:60], modes[0, 60:90], modes[0, 90:] = 1, 2, 3  # the hold, from 30, holds all three changes
    plain = plan_release_probes([path], modes, ProbeConfig(per_boundary=10, half_width=5), (5, 30), seed=0)
    assert len(plain) == 30 and all(p.kind == "gripper" for _, p in plain)
    config = ProbeConfig(per_boundary=10, half_width=5, final_stops=True)
    plan = plan_release_probes([path], modes, config, (5, 30), seed=0)
    stops = np.array([p.start for _, p in plan if p.kind == "stop"])
    assert len(plan) == 40 and len(stops) == 10 and stops.min() >= 85 and stops.max() <= 98  # clipped to the path
    assert len(set(stops)) > 3
    counted = plan_release_probes([path], modes, config, (5, 30), seed=0, count=8)
    assert len(counted) == 8 and sum(p.kind == "stop" for _, p in counted) == 2  # 8 over four changes
    back = modes.copy()
    back[0, 95:] = 2  # it ends in mode 2: the stops go around the last change into it, at 95
    stops = [p.start for _, p in plan_release_probes([path], back, config, (5, 30), seed=0) if p.kind == "stop"]
    assert min(stops) >= 90


def test_push_releases_sit_at_the_end_of_each_hold():
    opened, closed = -1.0, 1.0
    gripper = [opened] * 20 + [closed] * 61 + [opened] * 19  # closed at steps 20..80: held from 30
    path = Path(np.zeros((100, 3)), np.tile(np.eye(3), (100, 1, 1)), np.array(gripper), np.zeros(4))
    never = Path(np.zeros((60, 3)), np.tile(np.eye(3), (60, 1, 1)), np.full(60, opened), np.zeros(4))
    short = Path(np.zeros((50, 3)), np.tile(np.eye(3), (50, 1, 1)), np.array([opened] * 5 + [closed] * 20 + [opened] * 25),
                 np.zeros(4))  # held from 15 to 24: a window longer than the hold is clipped to it
    config, replay_config = ProbeConfig(push_releases=30, push_window=20), ReplayConfig()
    plan = plan_push_releases([path, never, short], config, replay_config, seed=0)
    assert [demo for demo, _ in plan] == [0] * 30 + [2] * 30
    starts = {demo: np.array([p.start for d, p in plan if d == demo]) for demo in (0, 2)}
    assert starts[0].min() >= 60 and starts[0].max() <= 80 and len(set(starts[0])) > 10
    assert starts[2].min() >= 15 and starts[2].max() <= 24
    assert all(p.kind == "push+release" and p.toggle_start == -1 for _, p in plan)
    assert plan == plan_push_releases([path, never, short], config, replay_config, seed=0)
    assert plan != plan_push_releases([path, never, short], config, replay_config, seed=1)


def test_a_perturbation_spans_its_detour_impulse_and_toggle():
    assert perturbation_span(Perturbation(kind="detour", start=5, end=20)) == (5, 20)
    assert perturbation_span(Perturbation(kind="impulse", start=5, steps=12)) == (5, 17)
    assert perturbation_span(Perturbation(kind="gripper", toggle_start=30, toggle_steps=6)) == (30, 36)
    assert perturbation_span(Perturbation(kind="detour+gripper", start=5, end=9, toggle_start=30,
                                          toggle_steps=6)) == (5, 36)


def test_replays_aimed_by_uncertainty_act_where_the_grounding_is_unsure():
    unsure = [np.zeros(100), np.zeros(100)]
    unsure[1][40:45] = 1.0  # demonstration 1 is unsure around step 42 only
    pool = [(d, Perturbation(kind="gripper", toggle_start=s, toggle_steps=3)) for d in (0, 1) for s in range(0, 97, 3)]
    picked = pick_uncertain(pool, unsure, 2, np.random.default_rng(0))
    assert len(picked) == 2 and len(set(map(id, picked))) == 2
    assert all(d == 1 and 37 <= p.toggle_start <= 44 for d, p in picked)
    assert [pool.index(x) for x in picked] == sorted(pool.index(x) for x in picked)  # the pool's order
