"""A real-face Character Transfer benchmark built from ICT FaceKit (MIT; ../shared/data).

Source: the generic face region (9,409 vertices, 9,230 quads) and its 53 artist-made
expressions. Target: another identity's neutral (``identity001``, same vertex order), as is
(quads split along one diagonal, like the source) or retopologised (every quad split at a new
centre vertex into 4 triangles: 18,639 vertices, 36,920 triangles).

The target's "artist" expressions are the source's expression offsets carried to the target
and reshaped by an individuality, one of :data:`KINDS`; each is a smooth function of the
position on the face and of the offset itself, so an example says something about its own
region and nothing about a region it does not move:

- ``exaggeration``: offsets scaled by a spatially varying factor (x1.6 at the mouth, x1.4 on
  the lids, x0.7 on the forehead);
- ``asymmetry``: the character's left side moves 35 % more and turned 12 degrees about the
  forward axis, its right side 20 % less;
- ``nonlinear``: lips and lids respond nonlinearly to the size of the motion (a large motion
  grows more than a small one) and the lips curl forward by the square of their motion;
- ``regional``: a style per region: brows lift twice as high, the mouth moves crooked (18
  degrees about the forward axis, and 30 % wider sideways), the cheeks move 40 % less.

On the retopologised target a centre vertex takes the mean of its quad's corners.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "face_mesh" / "ict_facekit" / \
    "ict_face_region.npz"

KINDS = ("exaggeration", "asymmetry", "nonlinear", "regional")
#: the artist's examples: one per part of the face first (4), then their other sides and a few more (8)
TRAINING = {4: ["jawOpen", "mouthSmile_L", "eyeBlink_L", "browInnerUp_R"],
            8: ["jawOpen", "mouthSmile_L", "eyeBlink_L", "browInnerUp_R",
                "mouthPucker", "eyeBlink_R", "browDown_L", "mouthFrown_R"]}

# landmarks of the ICT face region (cm; x to the character's left, y up, z forward)
_MOUTH = np.array([0.0, -5.0, 10.8])
_EYES = np.array([[3.4, 4.0, 9.6], [-3.4, 4.0, 9.6]])
_CHEEKS = np.array([[5.0, -1.5, 8.5], [-5.0, -1.5, 8.5]])


def available() -> bool:
    return DATA.is_file()


def load(path=DATA):
    """The source, the target identity and the quads.

    Returns
    -------
    dict with ``source`` [shape=(V, 3)], ``target`` [shape=(V, 3)], ``quads`` [shape=(Q, 4)],
    ``names`` (53), ``offsets`` [shape=(53, V, 3)] (the source's expressions as offsets)
    """
    d = np.load(path)
    counts = d["face_vertex_counts"]
    if not np.all(counts == 4):
        raise ValueError(f"{path}: expected quads only")
    quads = d["face_vertex_indices"].reshape(-1, 4).astype(np.int64)
    names = [str(n) for n in d["expression_names"]]
    src = d["neutral"].astype(np.float64)
    offsets = np.stack([d[f"expr_{n}"].astype(np.float64) - src for n in names])
    return {"source": src, "target": d["identity001"].astype(np.float64), "quads": quads, "names": names,
            "offsets": offsets}


def split_quads(quads):
    """Quads along their 0-2 diagonal [shape=(2Q, 3)]."""
    q = np.asarray(quads)
    return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


def retopologise(points, quads):
    """Every quad split at a new centre vertex into 4 triangles.

    Returns
    -------
    points : np.ndarray [shape=(V + Q, 3)], the old vertices first
    triangles : np.ndarray [shape=(4Q, 3)]
    centre_of : callable, (V, 3) offsets of the old vertices -> (V + Q, 3)
    source_quad : np.ndarray [shape=(4Q,)], the quad each triangle lies in
    """
    q = np.asarray(quads)
    V, Q = len(points), len(q)
    c = V + np.arange(Q)
    tri = np.concatenate([np.stack([q[:, i], q[:, (i + 1) % 4], c], axis=1) for i in range(4)])

    def centre_of(x):
        return np.concatenate([x, x[q].mean(axis=1)])

    return centre_of(np.asarray(points, dtype=np.float64)), tri, centre_of, np.tile(np.arange(Q), 4)


def _bump(p, centre, radius):
    return np.exp(-((p - centre) ** 2).sum(axis=-1) / (2.0 * radius ** 2))


def _rot_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _turn(d, angle, weight):
    """Offsets turned about the forward axis by `angle` times a per-vertex weight."""
    out = d.copy()
    a = angle * weight
    c, s = np.cos(a), np.sin(a)
    out[..., 0] = c * d[..., 0] - s * d[..., 1]
    out[..., 1] = s * d[..., 0] + c * d[..., 1]
    return out


def individuality(kind, points, offsets):
    """The artist's sculpts of a character: `offsets` reshaped by one individuality.

    Parameters
    ----------
    kind : one of :data:`KINDS`
    points : np.ndarray [shape=(V, 3)], the target neutral
    offsets : np.ndarray [shape=(K, V, 3)], the source's expressions as offsets

    Returns
    -------
    np.ndarray [shape=(K, V, 3)]
    """
    p = np.asarray(points, dtype=np.float64)
    d = np.asarray(offsets, dtype=np.float64)
    mouth = _bump(p, _MOUTH, 3.0)[:, None]
    lids = (_bump(p, _EYES[0], 1.8) + _bump(p, _EYES[1], 1.8))[:, None]
    cheeks = (_bump(p, _CHEEKS[0], 2.2) + _bump(p, _CHEEKS[1], 2.2))[:, None]
    forehead = (1.0 / (1.0 + np.exp(-(p[:, 1] - 7.0) / 0.8)))[:, None]
    brows = _bump(p[:, 1:2], 5.8, 1.3) * (np.abs(p[:, :1]) < 7.5)
    if kind == "exaggeration":
        return d * (1.0 + 0.6 * mouth + 0.4 * lids - 0.3 * forehead)
    if kind == "asymmetry":
        left = 1.0 / (1.0 + np.exp(-p[:, 0] / 1.2))
        turned = _turn(d, np.radians(12.0), left)
        return turned * (0.8 + 0.55 * left)[:, None]
    if kind == "nonlinear":
        size = np.linalg.norm(d, axis=-1, keepdims=True)
        zone = np.clip(mouth + lids, 0.0, 1.0)
        grow = 1.0 + zone * 0.9 * size / (size + 0.6)
        curl = np.zeros_like(d)
        curl[..., 2] = 0.25 * mouth[:, 0] * size[..., 0] ** 2 / (1.0 + size[..., 0])
        return d * grow + curl
    if kind == "regional":
        out = d.copy()
        out[..., 1] *= 1.0 + 1.0 * brows[:, 0]
        crooked = _turn(out, np.radians(18.0), mouth[:, 0])
        crooked[..., 0] *= 1.0 + 0.3 * mouth[:, 0]
        return crooked * (1.0 - 0.4 * cheeks)
    raise ValueError(f"unknown individuality {kind!r} (one of {', '.join(KINDS)})")


def cases(*, retopologised=(False, True), kinds=KINDS, path=DATA):
    """Every benchmark case: one per individuality and target topology.

    Yields
    ------
    dict with ``kind``, ``retopologised``, ``source`` (points, triangles, offsets, names),
    ``target`` (points, triangles), ``pairs`` [shape=(P, 2)] (target, source triangle: the
    triangles of the quad a target triangle lies in) and ``truth`` [shape=(53, Vt, 3)]
    """
    base = load(path)
    stri = split_quads(base["quads"])
    Q = len(base["quads"])
    for retopo in retopologised:
        if retopo:
            tpts, ttri, centre_of, quad = retopologise(base["target"], base["quads"])
            pairs = np.concatenate([np.stack([np.arange(len(ttri)), quad], axis=1),
                                    np.stack([np.arange(len(ttri)), quad + Q], axis=1)])
        else:
            tpts, ttri, centre_of = base["target"], stri, None
            pairs = np.stack([np.arange(len(stri))] * 2, axis=1)
        for kind in kinds:
            truth = individuality(kind, base["target"], base["offsets"])
            if centre_of is not None:
                truth = np.stack([centre_of(t) for t in truth])
            yield {"kind": kind, "retopologised": retopo, "names": base["names"],
                   "source": (base["source"], stri, base["offsets"]), "target": (tpts, ttri),
                   "pairs": pairs.astype(np.int64), "truth": truth}
