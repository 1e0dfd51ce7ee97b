"""The run-time mode monitor: forward moves, forbidden skips, and setbacks that ask the plan."""

import numpy as np

from modeground.policies.monitor import ModeMonitor
from modeground.spec import TaskSpec

CHAIN = TaskSpec.chain(3).feasibility_matrix()  # 0 -> 1 -> 2, reversals allowed


def run(monitor, predictions):
    return [monitor.update(step, p, np.zeros(2)) for step, p in enumerate(predictions)]


def test_a_drop_while_carrying_asks_the_plan_once_it_has_held_for_patience_steps():
    asked = []

    def resume(previous, current, state):
        asked.append((previous, current))
        return 0, "the object fell: reach it again"

    monitor = ModeMonitor(CHAIN, resume, patience=3)
    # reach, carry, then the object is dropped: the classifier sees reach again
    modes = run(monitor, [0, 0, 1, 1, 1, 0, 0, 0, 0, 1])
    assert modes == [0, 0, 1, 1, 1, 1, 1, 0, 0, 1]
    assert asked == [(1, 0)]
    kinds = [(e.step, e.kind, e.believed, e.predicted, e.resumed) for e in monitor.events]
    assert kinds == [(2, "forward", 0, 1, None), (7, "replan", 1, 0, 0), (9, "forward", 0, 1, None)]
    assert monitor.events[1].reason == "the object fell: reach it again"


def test_a_flicker_shorter_than_patience_is_not_a_setback():
    monitor = ModeMonitor(CHAIN, lambda *a: (0, ""), patience=3)
    assert run(monitor, [0, 1, 0, 0, 1, 1]) == [0, 1, 1, 1, 1, 1]
    assert [e.kind for e in monitor.events] == ["forward"]


def test_a_skip_the_plan_forbids_keeps_the_mode_and_is_logged_once():
    monitor = ModeMonitor(CHAIN)
    assert run(monitor, [0, 2, 2, 2, 1, 2]) == [0, 0, 0, 0, 1, 2]
    assert [(e.kind, e.step) for e in monitor.events] == [("invalid", 1), ("forward", 4), ("forward", 5)]


def test_the_plan_may_resume_a_later_mode_than_the_classifier_sees_and_is_not_asked_again():
    calls = []
    monitor = ModeMonitor(CHAIN, lambda p, c, s: calls.append((p, c)) or (1, "still held"), patience=2)
    assert run(monitor, [0, 1, 2, 0, 0, 0, 0]) == [0, 1, 2, 2, 1, 1, 1]
    assert calls == [(2, 0)]
