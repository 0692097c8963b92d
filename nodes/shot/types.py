"""Port type of the shot domain: a skinned character body."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kagura.runner import port_type

__all__ = ["Character"]


@port_type
@dataclass(eq=False)
class Character:
    """A skinned body: its skeleton at rest and one mesh with smooth skin weights.

    joint_names : list[str] [length J]; parents : np.ndarray [shape=(J,), int64], parents first
    rest_translations : np.ndarray [shape=(J, 3)], parent-local, in the body's units
    rest_rotations : np.ndarray [shape=(J, 4)], parent-local (w, x, y, z)
    points : np.ndarray [shape=(V, 3)], skeleton space at rest
    face_counts : np.ndarray [shape=(P,)]; face_indices : np.ndarray [shape=(sum(face_counts),)]
    joint_indices, joint_weights : np.ndarray [shape=(V, K)], weights of a vertex sum to 1
    head : str, the joint the face rides on
    meters_per_unit : float, 0.01 for centimetres
    """

    name: str
    joint_names: list
    parents: np.ndarray
    rest_translations: np.ndarray
    rest_rotations: np.ndarray
    points: np.ndarray
    face_counts: np.ndarray
    face_indices: np.ndarray
    joint_indices: np.ndarray
    joint_weights: np.ndarray
    head: str
    meters_per_unit: float = 0.01
    meta: dict = field(default_factory=dict)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def height(self) -> float:
        """Extent of the rest mesh along Y (up), in the body's units."""
        return float(np.ptp(np.asarray(self.points)[:, 1]))
