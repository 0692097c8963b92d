"""Port types of the mesh domain: a triangle correspondence, a region segmentation and the
blended individuality mappings of Character Transfer."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kagura.runner import port_type

__all__ = ["Correspondence", "Regions", "BlendedMappings"]


@port_type
@dataclass(eq=False)
class Correspondence:
    """Which source triangles each target triangle takes its deformation from.

    pairs : np.ndarray [shape=(P, 2), int64], ``(target_triangle, source_triangle)``
    n_target, n_source : triangle counts of the two meshes
    unmatched : share of target triangles with no source triangle, in [0, 1]
    method : ``"identity"`` (the same triangles), ``"vertices"`` (the same vertices, another
        triangulation: triangles mapped through their shared edges) or ``"markers"``
    deformed_source : np.ndarray [shape=(Vs, 3)] or None, the source fitted onto the target
    alignment : np.ndarray [shape=(4, 4)] or None, the similarity ``[[s R, t], [0, 1]]`` that
        carries the source into the target's frame and scale (estimated from the markers or
        the shared vertices); Deformation Transfer applies it to the source rig first. None:
        the meshes are aligned already
    """

    pairs: np.ndarray
    n_target: int
    n_source: int
    unmatched: float = 0.0
    method: str = "identity"
    deformed_source: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    alignment: np.ndarray | None = None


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


@port_type
@dataclass(eq=False)
class BlendedMappings:
    """The individuality of the artist's examples, blended per region for every blendshape
    (seed eq. 3.18-3.20): what the final solve of Character Transfer multiplies the rough
    gradients by, ``B_i = F_i J_i`` (eq. 3.21).

    Only the triangles whose region takes something from the examples are stored (the others
    keep the identity, i.e. plain DT), blendshape after blendshape, as in a CSR matrix:

    names : list of K blendshape names (those of the rough rig, in its order)
    n_triangles : F, triangles of the target mesh
    active : np.ndarray [shape=(N,), int64], triangle of every stored mapping; blendshape k's
        are rows ``starts[k]:starts[k + 1]``
    mappings : np.ndarray [shape=(N, 3, 3), float64], the blended mapping ``F_i`` of each
    starts : np.ndarray [shape=(K + 1,), int64]
    weights : np.ndarray [shape=(K, R, M), float64], the region weights they were blended with
        (eq. 3.16-3.17): one row per region, one column per training example
    training : list of M names of the artist examples the mappings were learnt from
    blend : ``"polar"`` (eq. 3.18-3.20) or ``"linear"`` (the fig. 3.5 baseline)
    inverted : np.ndarray [shape=(K,), int64], blended mappings with det <= 0 per blendshape
    inverted_examples : learnt (unblended) mappings with det <= 0, over all examples
    local : dict or None, the local individuality map the rough gradients go through first
        (``I + A_i (J_i - I)``, fitted per input: :func:`kagura.nodes.mesh.character.local_mappings`);
        None: the seed's method alone
    examples : np.ndarray [shape=(M, V, 3)] or None, the artist's examples (offsets), and
    example_of : np.ndarray [shape=(K,), int64] or None, the example each blendshape is (-1:
        none): those come out as sculpted
    """

    names: list
    n_triangles: int
    active: np.ndarray
    mappings: np.ndarray
    starts: np.ndarray
    weights: np.ndarray
    training: list
    blend: str = "polar"
    inverted: np.ndarray | None = None
    inverted_examples: int = 0
    local: dict | None = None
    examples: np.ndarray | None = None
    example_of: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def of(self, k: int):
        """Blendshape k's ``(active [shape=(n_k,)], mappings [shape=(n_k, 3, 3)])``."""
        a, b = int(self.starts[k]), int(self.starts[k + 1])
        return self.active[a:b], self.mappings[a:b]

    def dense(self, k: int) -> np.ndarray:
        """Blendshape k's mapping of every triangle [shape=(F, 3, 3)], the identity where none is stored."""
        out = np.broadcast_to(np.eye(3), (self.n_triangles, 3, 3)).copy()
        act, m = self.of(k)
        out[act] = m
        return out
