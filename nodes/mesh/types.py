"""Port types of the mesh domain: a triangle correspondence and a region segmentation."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kagura.runner import port_type

__all__ = ["Correspondence", "Regions"]


@port_type
@dataclass(eq=False)
class Correspondence:
    """Which source triangles each target triangle takes its deformation from.

    pairs : np.ndarray [shape=(P, 2), int64], ``(target_triangle, source_triangle)``
    n_target, n_source : triangle counts of the two meshes
    unmatched : share of target triangles with no source triangle, in [0, 1]
    method : ``"identity"`` or ``"markers"``
    deformed_source : np.ndarray [shape=(Vs, 3)] or None, the source fitted onto the target
    """

    pairs: np.ndarray
    n_target: int
    n_source: int
    unmatched: float = 0.0
    method: str = "identity"
    deformed_source: np.ndarray | None = None
    meta: dict = field(default_factory=dict)


@port_type
@dataclass(eq=False)
class Regions:
    """A segmentation of a mesh's triangles into regions.

    labels : np.ndarray [shape=(F,), int64], region of every triangle, 0..R-1
    names : list of R region names
    depth : levels of the hierarchical split that made it (0: hand-made)
    """

    labels: np.ndarray
    names: list
    depth: int = 0
    meta: dict = field(default_factory=dict)

    @property
    def n_regions(self) -> int:
        return len(self.names)
