"""robosuite's cameras as a :class:`~modeground.frames.Camera`: the images (or the object's
mask) a pixel classifier reads, with the robot's proprioception beside them.

A step's image is rendered from its flattened MuJoCo state, as robomimic's
``dataset_states_to_obs`` renders a low-dimensional dataset's images, so replays record
states only and a user's robomimic file gets its images the same way. The classifier's
inputs are feature rows, though, and a feature row does not hold the MuJoCo state: the
camera keeps the state behind every feature row of the records the domain has laid out
(:meth:`SceneCamera.register`) and renders that. Identical feature rows are identical
scenes up to the arm's null space, which no view in :data:`VIEWS` changes visibly.

Observations:

- ``image``: the ``agentview`` and ``robot0_eye_in_hand`` views, ``size`` x ``size`` RGB
  each, stacked along the channels (``(size, size, 6) uint8``), the classifier giving each
  view its own encoder;
- ``mask``: the object's binary mask in the eye-in-hand view from MuJoCo's segmentation
  rendering (``(size, size, 1)``, 0 or 255), the simulated counterpart of the paper's SAM
  mask on its scooping task.

Either way the classifier also reads :data:`PROPRIO` (the end effector's pose and the
finger opening) and no object pose. Rendering is headless (``MUJOCO_GL=egl``, or
``osmesa``), in ``workers`` processes; without a GPU, Mesa's software rasteriser takes
about 17 ms per 84 x 84 view, so the renderer turns off what costs time and is not needed
to see where things are: multisampling and the floor's reflection (measured: 56 ms before).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from typing import Callable, Sequence

import numpy as np

from modeground.domains.robosuite.tasks import ManipulationTask
from modeground.errors import InputError
from modeground.execute import Executor, chunks

OBSERVATIONS = ("state", "image", "mask")
VIEWS = ("agentview", "robot0_eye_in_hand")
MASK_VIEW = "robot0_eye_in_hand"
PROPRIO = ("robot0_eef_pos", "robot0_eef_quat", "gripper_state")
RENDER_PART = 256  # states a worker renders per task: a few seconds, so that the pool's workers stay balanced
CACHE_BYTES = 128 << 20  # rendered images kept: the demonstrations' (92 MB on Can), which evaluation renders thrice

_renderer: tuple[tuple, SceneRenderer] | None = None  # this process's renderer, by its context


def observation_shape(observations: str, size: int) -> tuple[int, int, int]:
    """``(H, W, C)`` of one step's ``image`` (the views' RGB stacked) or ``mask``."""
    return size, size, 1 if observations == "mask" else 3 * len(VIEWS)


class SceneRenderer:
    """A simulator with an offscreen renderer: flattened MuJoCo states -> images or masks,
    of the model ``model_xml`` (default: the task's, as a fresh simulator builds it)."""

    def __init__(self, task: ManipulationTask, observations: str, size: int, model_xml: str | None = None):
        import mujoco

        from modeground.domains.robosuite.sim import ManipulationSim

        self.sim = ManipulationSim(task, rendering=True)
        if model_xml is not None:
            self.sim.load_model(model_xml)
        self.observations, self.size = observations, size
        mjsim = self.sim.env.sim
        mjsim.model.vis.quality.offsamples = 0
        mjsim.model.vis.global_.offwidth = mjsim.model.vis.global_.offheight = size
        mjsim.render(width=size, height=size, camera_name=VIEWS[0])  # makes the render context
        context = mjsim._render_context_offscreen
        context.con.free()
        context._set_mujoco_context_and_buffers()  # rebuilt without multisampling, at the image's size
        context.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.object_geoms = self._object_geoms()

    def _object_geoms(self) -> np.ndarray:
        """The geom ids of the object's body and the bodies under it."""
        model = self.sim.env.sim.model
        parents = np.asarray(model.body_parentid)
        inside = np.zeros(len(parents), dtype=bool)
        inside[self.sim.object_body] = True
        for body in range(len(parents)):  # MuJoCo numbers a body after its parent
            inside[body] |= inside[parents[body]] and body != 0
        return np.flatnonzero(inside[np.asarray(model.geom_bodyid)])

    def render(self, states: np.ndarray) -> np.ndarray:
        """``states: (B, S)`` -> ``(B, size, size, C) uint8``."""
        mjsim, size = self.sim.env.sim, self.size
        out = []
        for state in states:
            mjsim.set_state_from_flattened(np.asarray(state, np.float64))
            mjsim.forward()
            if self.observations == "mask":
                segments = mjsim.render(width=size, height=size, camera_name=MASK_VIEW, segmentation=True)[::-1]
                mask = (segments[..., 0] == 5) & np.isin(segments[..., 1], self.object_geoms)  # 5: mjOBJ_GEOM
                out.append((mask[..., None] * 255).astype(np.uint8))
            else:
                out.append(np.concatenate([mjsim.render(width=size, height=size, camera_name=view)[::-1]
                                           for view in VIEWS], axis=-1))
        return np.stack(out) if out else np.zeros((0, *observation_shape(self.observations, size)), np.uint8)


def render_part(context: tuple, states: np.ndarray) -> np.ndarray:
    """What a worker runs: ``states`` rendered by this process's renderer of ``context``
    (task, observations, size, model XML), made on the first call."""
    global _renderer
    if _renderer is None or _renderer[0] != context:
        _renderer = (context, SceneRenderer(*context))
    return _renderer[1].render(states)


class SceneCamera:
    """``render(features: (..., D)) -> (..., size, size, C) uint8`` of the registered rows
    (``feature_names`` their layout); ``model_xml()`` gives the MJCF the states belong to
    (None: the task's model as a fresh simulator builds it).
    The last ``CACHE_BYTES`` of images rendered are kept; ``seconds`` and ``rendered``
    count the rendering done."""

    def __init__(self, task: ManipulationTask, feature_names: Sequence[str], observations: str = "image",
                 size: int = 84, workers: int = 2, model_xml: Callable[[], str | None] = lambda: None):
        if observations not in OBSERVATIONS[1:]:
            raise InputError(f"option '--observations' is {observations!r}; a camera sees one of "
                             f"{', '.join(OBSERVATIONS[1:])}")
        self.task, self.observations, self.size, self.workers = task, observations, size, workers
        self.model_xml = model_xml
        self.views = 1 if observations == "mask" else len(VIEWS)
        self.shape = observation_shape(observations, size)
        names = list(feature_names)
        self.proprio_columns = [i for i, name in enumerate(names) if name.split("[")[0] in PROPRIO]
        self.proprio_width = len(self.proprio_columns)
        self.renders_any_state = False  # a feature row does not hold the scene: only recorded rows are rendered
        self._rows: dict[bytes, int] = {}
        self._states: list[np.ndarray] = []
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self.seconds, self.rendered = 0.0, 0

    def register(self, features: np.ndarray, states: np.ndarray) -> None:
        """Keeps ``states: (T, S)``, the MuJoCo states behind ``features: (T, D)``."""
        features = np.ascontiguousarray(features, dtype=np.float32)
        for row, state in zip(features, states):
            key = row.tobytes()
            if key not in self._rows:
                self._rows[key] = len(self._states)
                self._states.append(np.asarray(state, np.float64))

    def proprio(self, features: np.ndarray) -> np.ndarray:
        return np.asarray(features, np.float32)[..., self.proprio_columns]

    def render(self, features: np.ndarray) -> np.ndarray:
        features = np.ascontiguousarray(features, dtype=np.float32)
        index = [self._index_of(row) for row in features.reshape(-1, features.shape[-1])]
        missing = sorted({i for i in index if i not in self._cache})
        fresh = dict(zip(missing, self._render([self._states[i] for i in missing])))
        out = np.zeros((len(index), *self.shape), np.uint8)
        for k, i in enumerate(index):
            out[k] = fresh[i] if i in fresh else self._cache[i]
        self._keep(fresh)
        return out.reshape(*features.shape[:-1], *self.shape)

    def _render(self, states: list[np.ndarray]) -> np.ndarray:
        started = time.perf_counter()
        context = (self.task, self.observations, self.size, self.model_xml())
        parts = chunks(np.asarray(states), RENDER_PART) if states else []
        images = list(Executor(self.workers).run(render_part, context, parts))
        self.seconds += time.perf_counter() - started
        self.rendered += len(states)
        return np.concatenate(images) if images else np.zeros((0, *self.shape), np.uint8)

    def _keep(self, images: dict[int, np.ndarray]) -> None:
        self._cache.update(images)
        while self._cache and len(self._cache) * int(np.prod(self.shape)) > CACHE_BYTES:
            self._cache.popitem(last=False)

    def _index_of(self, row: np.ndarray) -> int:
        index = self._rows.get(row.tobytes())
        if index is None:
            raise InputError("the camera was asked for a state of no recorded episode; a robosuite image "
                             "classifier sees only the demonstrations and replays its run laid out")
        return index
