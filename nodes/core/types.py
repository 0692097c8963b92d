"""The port types that several domains share: meshes, blendshape rigs, sampled tracks, trained
models and skeletal motion.

They live in the leaf domain so that every domain above can use them, and out of the runner,
which stores and fingerprints any registered port type without knowing what it means.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kagura.runner import port_type

__all__ = ["Mesh", "Rig", "Track", "Model", "MotionClip"]


@port_type
@dataclass(eq=False)
class Mesh:
    """A triangle mesh.

    points : np.ndarray [shape=(V, 3), float64]
    triangles : np.ndarray [shape=(F, 3), int64], counter-clockwise seen from outside
    tri_to_face : np.ndarray [shape=(F,), int64] or None
        index of the source polygon of each triangle when the mesh was triangulated from
        quads/n-gons, so per-polygon data (and the original topology) can be written back.
    face_counts, face_indices : np.ndarray or None
        the original polygon topology (USD's faceVertexCounts / faceVertexIndices).
    meta : dict, e.g. ``meters_per_unit`` (the length unit of `points`) and ``source`` (the file)
    """

    points: np.ndarray
    triangles: np.ndarray
    name: str = ""
    tri_to_face: np.ndarray | None = None
    face_counts: np.ndarray | None = None
    face_indices: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def n_vertices(self) -> int:
        return int(len(self.points))


@port_type
@dataclass(eq=False)
class Rig:
    """A blendshape rig: a neutral mesh and named dense per-vertex offsets.

    offsets : np.ndarray [shape=(S, V, 3)], shape k is ``neutral.points + offsets[k]``
    """

    neutral: Mesh
    names: list
    offsets: np.ndarray
    meta: dict = field(default_factory=dict)

    def shape(self, name: str) -> np.ndarray:
        """Vertex positions [shape=(V, 3)] of blendshape `name`."""
        return self.neutral.points + self.offsets[self.names.index(name)]


@port_type
@dataclass(eq=False)
class Track:
    """A sampled time series: values[t, c] is channel c at time ``start + t / fps`` seconds.

    values : np.ndarray [shape=(T, C)]
    """

    fps: float
    channels: list
    values: np.ndarray
    start: float = 0.0
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(len(self.values))

    def channel(self, name: str) -> np.ndarray:
        return self.values[:, self.channels.index(name)]


@port_type
@dataclass(eq=False)
class Model:
    """A trained model: its kind, a JSON config and its weights as named numpy arrays.

    Torch models store their ``state_dict`` as arrays, so loading one is weights-only by
    construction.
    """

    kind: str
    config: dict
    arrays: dict


@port_type
@dataclass(eq=False)
class MotionClip:
    """Skeletal motion.

    parents : np.ndarray [shape=(J,), int64], -1 for the root
    offsets : np.ndarray [shape=(J, 3)], rest offset of each joint from its parent
    root_translation : np.ndarray [shape=(T, 3)]
    rotations : np.ndarray [shape=(T, J, 4)], parent-local unit quaternions (w, x, y, z)
    meta : format details (BVH channel orders, end sites, units) so files round-trip
    translations : np.ndarray [shape=(T, J, 3)] or None
        per-frame parent-local offsets of every joint, for skeletons whose joints translate
        (BVH joints with position channels); ``[:, 0]`` is ignored (``root_translation``
        places the root).
        None: ``offsets`` hold at every frame. Older clips kept these as
        ``meta["translations"] = {joint: (T, 3)}``, which readers still accept.
    """

    name: str
    joint_names: list
    parents: np.ndarray
    offsets: np.ndarray
    root_translation: np.ndarray
    rotations: np.ndarray
    fps: float
    meta: dict = field(default_factory=dict)
    translations: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(len(self.rotations))
