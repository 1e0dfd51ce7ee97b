"""One robosuite simulator behind the names the rest of modeground uses.

Needs the ``[robosuite]`` extra. A :class:`ManipulationSim` creates its environment
once (Panda, default OSC pose controller, no camera, no renderer) and resets softly, so
one process replays many trajectories cheaply.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

from modeground.domains.robosuite.features import feature_matrix, pose_features
from modeground.domains.robosuite.tasks import ManipulationTask
from modeground.errors import InputError

CONTROL_FREQ = 20


def _errors_only(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.ERROR


def _warnings_and_up(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.WARNING


def import_robosuite():
    """robosuite, or a clear error naming the extra to install. Its import-time warnings
    (no private macro file, optional robot models) and its per-environment INFO lines are
    dropped; its warnings after import are kept."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    logger = logging.getLogger("robosuite_logs")
    logger.addFilter(_errors_only)
    try:
        import robosuite
    except ImportError:
        raise InputError("robosuite is not installed; install the extra: pip install 'modeground[robosuite]'") from None
    finally:
        logger.removeFilter(_errors_only)
    if _warnings_and_up not in logger.filters:
        logger.addFilter(_warnings_and_up)
    return robosuite


@dataclass(frozen=True)
class Scene:
    """Fixed geometry the ground-truth rules need: ``table_z``; Can's goal region
    ``goal_low``/``goal_high`` (xy of the bin-2 quadrant the success check accepts);
    Square's ``target_pos`` (the peg's centre) and ``target_top`` (the height of its top face,
    world z)."""

    table_z: float
    goal_low: np.ndarray | None = None
    goal_high: np.ndarray | None = None
    target_pos: np.ndarray | None = None
    target_top: float | None = None


@dataclass
class StepSignals:
    """What one simulator step tells the labelling: ``features (D,)``, ``contact`` between
    gripper and object, ``object_pos (3,)`` and the success check."""

    features: np.ndarray
    contact: bool
    object_pos: np.ndarray
    success: bool


class ManipulationSim:
    """``rendering``: also make the offscreen renderer (headless, ``MUJOCO_GL``), for
    :meth:`frame`; nothing else needs it."""

    def __init__(self, task: ManipulationTask, horizon: int = 2000, rendering: bool = False):
        suite = import_robosuite()
        self.task = task
        # the env's generator also draws Lift's cube size when the model is built: a fixed
        # seed gives every process (each replay worker) the same model
        self.env = suite.make(task.env_name, robots="Panda", has_renderer=False, has_offscreen_renderer=rendering,
                              use_camera_obs=False, use_object_obs=True, control_freq=CONTROL_FREQ, horizon=horizon,
                              ignore_done=True, hard_reset=False, reward_shaping=False, seed=0)
        self.env.reset()
        # MuJoCo saves the last model parsed in the process, whichever simulator parsed it,
        # so this one's is taken now
        self._xml = self.env.sim.model.get_xml()
        self._bind()

    # --- handles into the MuJoCo model ----------------------------------------------

    def _bind(self) -> None:
        env, sim = self.env, self.env.sim
        robot = env.robots[0]
        self.gripper = robot.gripper["right"]
        self.eef_site = robot.eef_site_id["right"]
        self.finger_qpos_index = [sim.model.get_joint_qpos_addr(j) for j in self.gripper.joints]
        if self.task.name == "lift":
            self.object_model, self.object_body = env.cube, env.cube_body_id
            self.scene = Scene(table_z=float(env.model.mujoco_arena.table_offset[2]))
        elif self.task.name == "can":
            self.object_model = env.objects[env.object_id]
            self.object_body = env.obj_body_id[self.object_model.name]
            low = env.bin2_pos[:2].copy()  # the quadrant of bin 2 that not_in_bin accepts for the can (id 3)
            self.scene = Scene(table_z=float(env.bin2_pos[2]), goal_low=low, goal_high=low + env.bin_size[:2] / 2)
        else:
            self.object_model = env.nuts[env.nut_id]
            self.object_body = env.obj_body_id[self.object_model.name]
            peg_geom = sim.model.body_geomadr[env.peg1_body_id]  # the square peg's collision box
            self.scene = Scene(table_z=float(env.table_offset[2]),
                               target_pos=np.array(sim.data.body_xpos[env.peg1_body_id]),
                               target_top=float(sim.data.geom_xpos[peg_geom][2] + sim.model.geom_size[peg_geom][2]))

    # --- reading the state ------------------------------------------------------------

    def raw_poses(self) -> dict[str, np.ndarray]:
        from robosuite.utils.transform_utils import convert_quat, mat2quat

        data = self.env.sim.data
        poses = {
            "object_pos": np.array(data.body_xpos[self.object_body]),
            "object_quat": convert_quat(np.array(data.body_xquat[self.object_body]), to="xyzw"),
            "eef_pos": np.array(data.site_xpos[self.eef_site]),
            "eef_quat": mat2quat(np.array(data.site_xmat[self.eef_site]).reshape(3, 3)),
            "finger_qpos": np.array([data.qpos[i] for i in self.finger_qpos_index]),
        }
        if self.task.target:
            poses["target_pos"] = self.scene.target_pos
        return poses

    def features(self) -> np.ndarray:
        """``(D,) float32`` in ``task.feature_names`` order."""
        return feature_matrix(self.task, pose_features(self.task, **self.raw_poses()))

    def contact(self) -> bool:
        return bool(self.env.check_contact(self.gripper, self.object_model))

    def success(self) -> bool:
        return bool(self.env._check_success())

    def signals(self) -> StepSignals:
        return StepSignals(self.features(), self.contact(), np.array(self.env.sim.data.body_xpos[self.object_body]),
                           self.success())

    # --- driving it -------------------------------------------------------------------

    def reset(self, seed: int) -> np.ndarray:
        """A seeded placement of the objects; returns the flattened MuJoCo state."""
        # the placement sampler and the robot's initial noise hold this very generator,
        # so its state is set in place rather than replaced
        self.env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
        self.env.reset()
        return self.state()

    def reset_to(self, state: np.ndarray) -> None:
        """Restores a flattened MuJoCo state (robomimic's ``states`` row), controller included:
        the OSC's nullspace target is otherwise the noisy joint configuration env.reset drew,
        and the replay would depend on the generator's history."""
        self.env.reset()
        self.env.sim.set_state_from_flattened(np.asarray(state, dtype=np.float64))
        self.env.sim.forward()
        robot = self.env.robots[0]
        robot.part_controllers["right"].update_initial_joints(self.env.sim.data.qpos[robot._ref_joint_pos_indexes])

    def state(self) -> np.ndarray:
        return np.array(self.env.sim.get_state().flatten())

    def step(self, action: np.ndarray) -> None:
        self.env.step(np.asarray(action, dtype=np.float64))
        # after mj_step, poses lag the integrated state by one physics step; forward makes
        # what is read now the pose of the state stored now (mj_forward leaves the state be)
        self.env.sim.forward()

    def frame(self, camera: str = "agentview", size: int = 256) -> np.ndarray:
        """``(size, size, 3) uint8``: the camera's view now, upright."""
        return np.asarray(self.env.sim.render(width=size, height=size, camera_name=camera))[::-1].copy()

    def model_xml(self) -> str:
        return self._xml

    def load_model(self, xml: str, where: str = "") -> None:
        """Rebuilds the simulator from an MJCF string, a file's ``model_file``, as robomimic
        does before restoring a demonstration's states: they belong to that model (Lift draws
        its cube's size when it builds one). Asset paths are pointed at this robosuite
        install; the same string twice loads once."""
        if xml == self._xml:
            return
        try:
            self.env.reset_from_xml_string(self.env.edit_model_xml(xml))
        except Exception as error:  # MuJoCo's XML and compile errors have no common type
            raise InputError(f"'model_file' does not load in this robosuite ({error})", where) from error
        self._xml = xml
        self._bind()

    def env_args(self) -> dict:
        """robomimic's ``env_args`` attribute for files written from this simulator."""
        return {"env_name": self.task.env_name, "type": 1,
                "env_kwargs": {"robots": ["Panda"], "control_freq": CONTROL_FREQ, "has_renderer": False,
                               "has_offscreen_renderer": False, "use_camera_obs": False, "use_object_obs": True,
                               "ignore_done": True, "reward_shaping": False}}
