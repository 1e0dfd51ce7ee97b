"""What arm domains share: release, impulse and stop onsets in the trajectory layout."""

from types import SimpleNamespace

import numpy as np
import pytest

from modeground.errors import InputError
from modeground.manipulation.grounding import require_successful, successful_demonstrations, trajectory_set
from modeground.manipulation.paths import motion_onset, release_onset, stop_onset

CLOSED, OPEN = 1.0, -1.0


class Episode(SimpleNamespace):
    def __len__(self) -> int:
        return len(self.actions)


def episode(gripper: list[float], **perturbation) -> Episode:
    n = len(gripper)
    return Episode(features=np.zeros((n, 2), np.float32), actions=np.c_[np.zeros((n, 3)), gripper], success=True,
                   attrs={"perturbation": perturbation})


def test_a_release_counts_once_the_gripper_had_time_to_close():
    commands = [OPEN] * 10 + [CLOSED] * 15 + [OPEN] * 5 + [CLOSED] * 20  # the toggle opens at step 25
    toggled = episode(commands, kind="gripper", toggle_start=25, toggle_steps=5)
    assert release_onset(toggled) == ("gripper release", 25, 30)  # closed 15 steps: robosuite's 10 have passed
    assert release_onset(toggled, travel_steps=20) == ("", 0, 0)  # a Sawyer's 20 have not


def test_impulse_onsets_join_the_layout_only_when_asked():
    impulse = episode([OPEN] * 40, kind="impulse", start=12, steps=20, push_began=13)
    detour = episode([OPEN] * 40, kind="detour", start=12, end=30, push_began=13)
    assert motion_onset(impulse) == ("impulse", 13, 14) and motion_onset(detour) == ("", 0, 0)
    assert trajectory_set(("a", "b"), [impulse, detour]).perturbations == ("", "")
    laid_out = trajectory_set(("a", "b"), [impulse, detour], motions=True)
    assert laid_out.perturbations == ("impulse", "") and laid_out.perturbed_steps.tolist() == [[13, 14], [0, 0]]


def test_a_stop_s_onset_is_where_it_came_to_rest_and_a_release_keeps_its_own():
    stopped = episode([OPEN] * 30, kind="stop", start=18)
    released = episode([OPEN] * 10 + [CLOSED] * 25 + [OPEN] * 5, kind="gripper", toggle_start=35, toggle_steps=5)
    assert stop_onset(stopped) == ("stop", 29, 30) and stop_onset(released) == ("", 0, 0)
    assert trajectory_set(("a", "b"), [stopped, released]).perturbations == ("", "gripper release")
    laid_out = trajectory_set(("a", "b"), [stopped, released], stops=True)
    assert laid_out.perturbations == ("stop", "gripper release")
    assert laid_out.perturbed_steps.tolist() == [[29, 30], [35, 40]]


def test_demonstrations_are_the_first_successful_attempts_and_a_failing_demonstrator_is_named():
    tried = []

    def attempt(a: int) -> Episode:
        tried.append(a)
        return Episode(success=a % 3 != 0)  # attempts 0, 3, 6, ... fail

    assert successful_demonstrations(attempt, 3, "the test") and tried == [0, 1, 2, 3, 4]
    with pytest.raises(InputError, match="the test's expert succeeded 0 times in 6 attempts"):
        successful_demonstrations(lambda a: Episode(success=False), 2, "the test's expert")


def test_demonstrations_from_a_file_must_all_have_succeeded():
    demos = [Episode(success=True), Episode(success=False)]
    assert require_successful(demos[:1], "demos.hdf5") == demos[:1]
    with pytest.raises(InputError, match="data/demo_1 is marked failed"):
        require_successful(demos, "demos.hdf5")
