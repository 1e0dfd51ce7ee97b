"""Ground-truth modes from events, and the task table (no simulator needed)."""

import numpy as np
import pytest

from modeground.domains.metaworld.modes import modes_from_events
from modeground.domains.metaworld.tasks import TASKS, get_task
from modeground.errors import InputError


def test_each_mode_starts_at_its_event_after_the_previous_one():
    events = np.zeros((10, 2), dtype=bool)
    events[1, 1] = True   # at the goal before the grasp: does not count
    events[3:, 0] = True  # grasped from step 3
    events[7, 1] = True   # at the goal from step 7
    assert modes_from_events(events).tolist() == [0, 0, 0, 1, 1, 1, 1, 2, 2, 2]


def test_an_event_that_never_comes_leaves_the_later_modes_out():
    events = np.zeros((5, 3), dtype=bool)
    events[2:, 0] = True
    events[4, 2] = True  # lowered, but never aligned
    assert modes_from_events(events).tolist() == [0, 0, 1, 1, 1]


def test_features_follow_the_observed_objects_and_goal():
    assert TASKS["pick-place-v3"].feature_names[:6] == tuple(f"puck{s}[{i}]" for s in ("_pos", "_to_robot0_eef_pos")
                                                             for i in range(3))
    hammer = dict(TASKS["hammer-v3"].features)
    assert hammer["nail_pos"] == 3 and "goal_pos" not in hammer and hammer["gripper_state"] == 1
    assert TASKS["assembly-v3"].num_modes == 4 and len(TASKS["assembly-v3"].feature_names) == 16
    with pytest.raises(InputError, match="unknown Meta-World task 'reach-v3'"):
        get_task("reach-v3")


def test_each_task_has_a_recorded_plan_over_its_features():
    from modeground.llm.parse import parse_reply
    from modeground.llm.recordings import find_recording

    for task in TASKS.values():
        recording = find_recording(task.description)
        assert recording.features == tuple(name for name, _ in task.features)
        spec = parse_reply(recording.reply, recording.features).spec
        assert spec.num_modes == task.num_modes and set(spec.features) <= set(recording.features)
