"""robomimic-layout HDF5 files: our own and robomimic's (robosuite extra)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from modeground.domains.robosuite.tasks import TASKS
from modeground.errors import InputError

robosuite = pytest.importorskip("robosuite", reason="the [robosuite] extra is not installed")
pytestmark = pytest.mark.robosuite

import h5py  # noqa: E402

from modeground.domains.robosuite.dataset import (  # noqa: E402
    episode_to_trajectory,
    load_episodes,
    to_trajectory_set,
)
from modeground.domains.robosuite.robomimic import (  # noqa: E402
    Trajectory,
    write_trajectories,
)
from modeground.domains.robosuite.sim import ManipulationSim  # noqa: E402


def test_hdf5_round_trip_reads_like_robomimic(lift, tmp_path):
    sim, demos = lift
    task = TASKS["lift"]
    write_trajectories(tmp_path / "demos.hdf5", [episode_to_trajectory(task, d, sim.model_xml()) for d in demos],
                       sim.env_args())
    with h5py.File(tmp_path / "demos.hdf5", "r") as f:  # what a robomimic reader looks at
        assert sorted(f["data"].keys()) == ["demo_0", "demo_1"]
        assert f["data"].attrs["total"] == sum(len(d) for d in demos)
        group = f["data/demo_1"]
        assert group.attrs["num_samples"] == len(demos[1])
        assert group["obs/cube_pos"].shape == (len(demos[1]), 3)
        assert group["actions"].shape == (len(demos[1]), 7)
        assert group["dones"][-1] == 1 and group.attrs["success"]
        assert "<mujoco" in group.attrs["model_file"]
    loaded = load_episodes(task, tmp_path / "demos.hdf5")
    np.testing.assert_array_equal(loaded[1].features, demos[1].features)
    # quaternions written with the other sign (as earlier versions wrote objects' at w < 0) read as ours
    flipped = [episode_to_trajectory(task, d, sim.model_xml()) for d in demos]
    for trajectory in flipped:
        for name in ("cube_quat", "cube_to_robot0_eef_quat", "robot0_eef_quat"):
            trajectory.obs[name] = -trajectory.obs[name]
    write_trajectories(tmp_path / "flipped.hdf5", flipped, sim.env_args())
    np.testing.assert_array_equal(load_episodes(task, tmp_path / "flipped.hdf5")[1].features, demos[1].features)
    # a file with robosuite's own obs keys only, as robomimic writes: features and contacts
    # are recomputed from the states
    bare = [Trajectory({"robot0_eef_pos": d.features[:, :3]}, d.actions, d.states) for d in demos]
    write_trajectories(tmp_path / "ph.hdf5", bare, sim.env_args())
    with pytest.raises(InputError, match="needs the simulator"):
        load_episodes(task, tmp_path / "ph.hdf5")
    recomputed = load_episodes(task, tmp_path / "ph.hdf5", sim)
    np.testing.assert_allclose(recomputed[1].features, demos[1].features, atol=1e-5)
    np.testing.assert_array_equal(recomputed[1].contact, demos[1].contact)
    assert recomputed[1].success  # robomimic's files hold successful demonstrations
    data = to_trajectory_set(task, loaded)
    assert data.lengths.tolist() == [len(d) for d in demos]


def test_states_are_recomputed_in_the_model_their_file_names(lift, tmp_path):
    """robomimic's demonstrations each carry the MJCF their states belong to (Lift draws its
    cube's size per model): recomputing features loads it, and a broken one is refused.
    Each simulator names its own model, though MuJoCo saves the last one parsed anywhere."""
    sim, demos = lift
    task = TASKS["lift"]
    ManipulationSim(TASKS["square"])  # MuJoCo's "last parsed model" is now the square's
    larger, count = re.subn(r'(name="cube_g0(?:_vis)?" size=)"[^"]*"', r'\1"0.03 0.03 0.03"', sim.model_xml())
    assert count == 2  # the cube's collision and visual geoms
    bare = [Trajectory({}, d.actions, d.states, model_file=larger) for d in demos]
    write_trajectories(tmp_path / "ph.hdf5", bare, sim.env_args())
    other = ManipulationSim(task)
    recomputed = load_episodes(task, tmp_path / "ph.hdf5", other)
    cube = other.env.sim.model.geom_name2id("cube_g0")
    np.testing.assert_allclose(other.env.sim.model.geom_size[cube], [0.03, 0.03, 0.03])
    np.testing.assert_allclose(recomputed[1].features, demos[1].features, atol=1e-5)  # poses come from the states
    # the larger cube is touched before the fingers reach the original's faces
    assert recomputed[1].contact.sum() > demos[1].contact.sum()
    bare[1].model_file = "<mujoco><worldbody><geom type='nonsense'/></worldbody></mujoco>"
    write_trajectories(tmp_path / "broken.hdf5", bare, sim.env_args())
    with pytest.raises(InputError, match=r"demo_1.*'model_file' does not load"):
        load_episodes(task, tmp_path / "broken.hdf5", other)
