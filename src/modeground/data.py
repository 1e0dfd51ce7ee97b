"""Trajectory sets: states with success labels, the `.npz` trajectory file (the README's 'File formats')."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modeground.errors import InputError
from modeground.io import atomic_path
from modeground.rotations import continuous_quaternions, quaternion_columns


@dataclass
class TrajectorySet:
    """``states: (N, T, D) float32``, ``success: (N,) bool``, ``lengths: (N,) int64``
    (valid steps per trajectory; steps past a length are padding), ``feature_names: (D,)``.

    Where a replay's perturbation is known: ``perturbations: (N,)`` its kind ("" for none
    or unknown) and ``perturbed_steps: (N, 2) int64``, the steps ``[start, stop)`` it acted
    on (``[0, 0)`` for none); the outcome loss (``losses.outcome_loss``) reads them."""

    states: np.ndarray
    success: np.ndarray
    lengths: np.ndarray | None = None
    feature_names: tuple[str, ...] = ()
    perturbations: tuple[str, ...] = ()
    perturbed_steps: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.states)
        if self.lengths is None:
            self.lengths = np.full(n, self.states.shape[1], dtype=np.int64)
        if not self.feature_names:
            self.feature_names = tuple(f"x{d}" for d in range(self.states.shape[2]))
        if not self.perturbations:
            self.perturbations = ("",) * n
        if self.perturbed_steps is None:
            self.perturbed_steps = np.zeros((n, 2), dtype=np.int64)
        self._check_perturbations()

    def _check_perturbations(self) -> None:
        n, spans = len(self.states), self.perturbed_steps
        if len(self.perturbations) != n:
            raise ValueError(f"'perturbations' has {len(self.perturbations)} entries; expected {n}, one per trajectory")
        if spans.shape != (n, 2):
            raise ValueError(f"'perturbed_steps' has shape {spans.shape}; expected ({n}, 2) [start, stop) rows")
        perturbed = self.perturbed
        if (spans[perturbed, 0] >= self.lengths[perturbed]).any():
            raise ValueError("'perturbed_steps' holds a perturbation that starts past its trajectory's end "
                             "(expected each recorded perturbation starting inside its trajectory)")

    def __len__(self) -> int:
        return len(self.states)

    @property
    def mask(self) -> np.ndarray:
        """``(N, T) bool``: True on valid steps."""
        return np.arange(self.states.shape[1])[None, :] < self.lengths[:, None]

    def subset(self, index) -> TrajectorySet:
        return TrajectorySet(self.states[index], self.success[index], self.lengths[index], self.feature_names,
                             tuple(np.array(self.perturbations, dtype=object)[index]), self.perturbed_steps[index])

    def digest(self) -> str:
        """SHA-256 of the labelled trajectories (valid steps only, features and perturbations
        included): what a saved training state is checked against before it is resumed."""
        digest = hashlib.sha256(repr((self.feature_names, self.perturbations)).encode())
        for array in (self.states[self.mask], self.success, self.lengths, self.perturbed_steps):
            digest.update(np.ascontiguousarray(array).tobytes())
        return digest.hexdigest()

    def state_changes(self) -> np.ndarray:
        """``(N, T-1, D) float32``: ``s_{t+1} - s_t``, each quaternion (the columns
        ``<name>_quat[0..3]``, see :func:`quaternion_columns`) made continuous along its
        trajectory first (:func:`continuous_quaternions`). q and -q are one rotation and
        features choose a sign per state, so a rotation that crosses where that choice flips
        (an object tumbling) would otherwise show a jump of about 2 that no motion made."""
        changes = self.states[:, 1:] - self.states[:, :-1]
        for columns in quaternion_columns(self.feature_names):
            quats = continuous_quaternions(self.states[..., columns])
            changes[..., columns] = quats[:, 1:] - quats[:, :-1]
        return changes

    @property
    def perturbed(self) -> np.ndarray:
        """``(N,) bool``: which trajectories record the perturbation they were replayed with."""
        return np.array([bool(kind) for kind in self.perturbations], dtype=bool)

    @property
    def has_perturbations(self) -> bool:
        return bool(self.perturbed.any())

    def select_features(self, features: tuple[str, ...] | list[str]) -> TrajectorySet:
        """The columns of ``features``: a name selects the column of that name, or the columns
        ``name[0]``, ``name[1]``, ... of a vector feature. A set without stored names (the
        default ``x0, x1, ...``) is returned whole."""
        if not features or self.feature_names == tuple(f"x{d}" for d in range(self.states.shape[2])):
            return self
        columns = []
        for feature in features:
            matched = [d for d, name in enumerate(self.feature_names)
                       if name == feature or name.startswith(f"{feature}[")]
            if not matched:
                raise InputError(f"the spec selects the feature {feature!r}, but the trajectories' feature_names "
                                 f"are {', '.join(self.feature_names)}")
            columns += [d for d in matched if d not in columns]
        if columns == list(range(self.states.shape[2])):
            return self
        return TrajectorySet(self.states[..., columns], self.success, self.lengths,
                             tuple(self.feature_names[d] for d in columns), self.perturbations, self.perturbed_steps)

    def save(self, path: str | Path) -> None:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(
                    f,
                    states=self.states.astype(np.float32),
                    success=self.success.astype(bool),
                    lengths=self.lengths.astype(np.int64),
                    feature_names=np.array(self.feature_names),
                    **({"perturbations": np.array(self.perturbations), "perturbed_steps": self.perturbed_steps}
                       if self.has_perturbations else {}),
                )

    @classmethod
    def load(cls, path: str | Path, require_both_labels: bool = False) -> TrajectorySet:
        """Reads and validates a trajectory file; every problem is one clear sentence."""
        path = Path(path)
        src = str(path)
        if not path.is_file():
            raise InputError("file not found", src)
        try:
            archive = np.load(path, allow_pickle=False)
            arrays = {k: archive[k] for k in archive.files}
        except Exception as err:  # numpy raises many types for a corrupt archive
            raise InputError(f"not a readable .npz trajectory file ({type(err).__name__})", src) from None
        return cls.from_arrays(arrays, src, require_both_labels)

    @classmethod
    def from_arrays(cls, arrays: dict, src: str, require_both_labels: bool = False) -> TrajectorySet:
        for key in ("states", "success"):
            if key not in arrays:
                raise InputError(f"missing array {key!r}; a trajectory file needs 'states' (N, T, D) and 'success' (N,)", src)
        states, success = arrays["states"], arrays["success"]
        if states.ndim != 3 or not np.issubdtype(states.dtype, np.number):
            raise InputError(f"field 'states' has shape {states.shape}; expected a numeric (N, T, D) array", src)
        n, t, _ = states.shape
        if n == 0 or t < 2:
            raise InputError(f"field 'states' has shape {states.shape}; expected N >= 1 trajectories of T >= 2 steps", src)
        if success.shape != (n,):
            raise InputError(f"field 'success' has shape {success.shape}; expected ({n},) to match 'states'", src)
        if success.dtype != bool and not np.isin(success, [0, 1]).all():
            raise InputError("field 'success' must hold booleans (or 0/1)", src)
        lengths = arrays.get("lengths")
        if lengths is not None:
            if lengths.shape != (n,) or not np.issubdtype(lengths.dtype, np.integer):
                raise InputError(f"field 'lengths' has shape {lengths.shape}; expected ({n},) integers", src)
            if (lengths < 2).any() or (lengths > t).any():
                raise InputError(f"field 'lengths' must lie in 2..{t}", src)
        valid = np.arange(t)[None, :] < (lengths if lengths is not None else np.full(n, t))[:, None]
        if not np.isfinite(states[valid]).all():
            bad = int(np.argwhere(~np.isfinite(states) & valid[..., None])[0, 0])
            raise InputError(f"field 'states' holds NaN or inf (first in trajectory {bad})", src)
        success = success.astype(bool)
        if require_both_labels and (success.all() or not success.any()):
            label = "successful" if success.all() else "failing"
            raise InputError(f"field 'success' marks every trajectory {label}; training needs both successes and failures", src)
        names = arrays.get("feature_names")
        names = tuple(str(x) for x in names) if names is not None else ()
        if names and len(names) != states.shape[2]:
            raise InputError(f"field 'feature_names' has {len(names)} names for D = {states.shape[2]} features", src)
        lengths = np.full(n, t, dtype=np.int64) if lengths is None else lengths.astype(np.int64)
        kinds, spans = _perturbations_from(arrays, lengths, src)
        try:
            return cls(states.astype(np.float32), success, lengths, names, kinds, spans)
        except ValueError as err:  # the recorded perturbations, checked where any set is made
            raise InputError(f"field {err}", src) from None

    @staticmethod
    def concatenate(sets: list[TrajectorySet]) -> TrajectorySet:
        """Joins sets of equal D; a shorter T is padded to the longest by repeating each
        trajectory's last row (padding past ``lengths``, which it keeps)."""
        longest = max(s.states.shape[1] for s in sets)
        return TrajectorySet(
            np.concatenate([s.padded_states(longest) for s in sets]),
            np.concatenate([s.success for s in sets]),
            np.concatenate([s.lengths for s in sets]),
            sets[0].feature_names,
            sum((s.perturbations for s in sets), ()),
            np.concatenate([s.perturbed_steps for s in sets]),
        )

    def padded_states(self, steps: int) -> np.ndarray:
        """``(N, steps, D)``: the states, the last row repeated out to ``steps``."""
        extra = steps - self.states.shape[1]
        return self.states if extra <= 0 else np.concatenate([self.states, np.repeat(self.states[:, -1:], extra, 1)], 1)

def _perturbations_from(arrays: dict, lengths: np.ndarray, src: str) -> tuple[tuple[str, ...], np.ndarray | None]:
    """The optional ``perturbations (N,)`` and ``perturbed_steps (N, 2)`` of a trajectory file,
    checked (``TrajectorySet`` itself checks that each recorded perturbation starts inside
    its trajectory)."""
    if "perturbations" not in arrays and "perturbed_steps" not in arrays:
        return (), None
    n = len(lengths)
    kinds, spans = arrays.get("perturbations"), arrays.get("perturbed_steps")
    if kinds is None or spans is None:
        raise InputError("fields 'perturbations' and 'perturbed_steps' come together; the file has only one", src)
    if kinds.shape != (n,) or kinds.dtype.kind not in "US":
        raise InputError(f"field 'perturbations' has shape {kinds.shape} and dtype {kinds.dtype}; "
                         f"expected ({n},) strings", src)
    if spans.shape != (n, 2) or not np.issubdtype(spans.dtype, np.integer):
        raise InputError(f"field 'perturbed_steps' has shape {spans.shape}; expected ({n}, 2) integers", src)
    if (spans[:, 0] < 0).any() or (spans[:, 0] > spans[:, 1]).any() or (spans[:, 1] > lengths).any():
        raise InputError("field 'perturbed_steps' holds a span [start, stop) outside 0 <= start <= stop <= length", src)
    return tuple(str(k) for k in kinds), spans.astype(np.int64)
