"""The appendix's ground-truth modes, from contacts and object poses."""

from __future__ import annotations

import numpy as np

from modeground.domains.robosuite.modes import ground_truth_modes
from modeground.domains.robosuite.sim import Scene
from modeground.domains.robosuite.tasks import TASKS


def test_ground_truth_rules_follow_events_in_order():
    scene = Scene(table_z=0.8)
    contact = np.array([0, 0, 1, 1, 0, 0, 0], bool)
    z = np.array([0.82, 0.82, 0.82, 0.83, 0.835, 0.9, 0.81])
    modes = ground_truth_modes(TASKS["lift"], scene, contact, np.c_[np.zeros((7, 2)), z])
    # contact at step 2, above 4 cm from step 5; later events never move a mode back
    assert modes.tolist() == [0, 0, 1, 1, 1, 2, 2]


def test_square_lowered_begins_as_the_nut_passes_the_peg_top():
    """Aligned within the success radius, then lowered once the nut's centre is below the
    peg's top face (not below a height of its own over the table)."""
    scene = Scene(table_z=0.82, target_pos=np.array([0.23, 0.1, 0.85]), target_top=0.95)
    contact = np.array([0, 1, 1, 1, 1, 1, 1], bool)
    xy = np.array([[0, 0], [0, 0], [0.15, 0.1], [0.22, 0.1], [0.23, 0.1], [0.23, 0.1], [0.23, 0.1]])
    z = np.array([0.83, 0.83, 1.05, 0.97, 0.96, 0.94, 0.90])
    modes = ground_truth_modes(TASKS["square"], scene, contact, np.c_[xy, z])
    # within 3 cm from step 3; the centre below 0.95 from step 5, though 12 cm over the table there
    assert modes.tolist() == [0, 1, 1, 2, 2, 3, 3]
