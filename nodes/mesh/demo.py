"""Deterministic demo assets for Character Transfer: a human source rig, a character target
and the "artist" sculpts of the character that carry individuality.

Nothing is downloaded: faces are procedural surfaces over a parameter disc ``(u, v)``
(u to the character's left, v up), triangulated with holes for the eyes and a slit mouth,
with a separate eyeball mesh per eye (so meshes have several connected components).

- Source (human): a regular-grid triangulation, about 2.6K vertices, small eyes, narrow mouth.
- Target (character, the seed's monkey stand-in): a jittered hexagonal triangulation (a
  different topology), about 5K vertices, big eyes, a wide mouth on a protruding muzzle.
- Expressions: 16 ARKit-named shapes defined relative to each face's own features, so the
  target's "generic" version already differs from what Deformation Transfer makes of the
  source's (DT copies per-triangle deformation, not feature-relative motion).
- Artist sculpts = the target's generic expression plus the character's individuality, which
  DT cannot reproduce:
    * lips that curl: outward (up to 150 degrees in mouthFunnel) when the mouth pushes forward
      or opens, inward (130 degrees, a tight-lipped grin) when the corners pull back, instead
      of only stretching,
    * an asymmetric smile (the left corner and cheek rise 1.35 times as much over a wider
      area, the right corner 0.75 times, with a dimple),
    * eyelids that close along the eyeball (the lid bulges forward as it closes),
    * a lower lip that curls down when the jaw opens.
- :func:`artist_combination` applies the same rules to a mix of expressions (curl angles add
  up), the ground truth of the blending study (fig. 3.5).

Every vertex's ``(u, v)`` is kept so that hand-made regions (:func:`hand_regions`) and marker
pairs (:func:`landmark_markers`) can be placed on features.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import Delaunay, cKDTree

__all__ = [
    "Face",
    "HUMAN",
    "CHARACTER",
    "EXPRESSIONS",
    "DEFAULT_TRAINING",
    "RELATIVES",
    "build_face",
    "generic_expression",
    "artist_expression",
    "artist_combination",
    "COMBINATIONS",
    "landmark_markers",
    "hand_regions",
    "make_demo",
]

#: the 16 expressions of the demo rig (ARKit names)
EXPRESSIONS = (
    "jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft", "eyeBlinkRight",
    "mouthFunnel", "mouthPucker", "mouthStretchLeft", "mouthDimpleLeft", "mouthLowerDownLeft",
    "mouthLowerDownRight", "eyeSquintLeft", "mouthUpperUpLeft", "browInnerUp", "cheekPuff",
    "mouthRollLower",
)
#: the four expressions the artist sculpts as training examples (the seed uses four): one
#: per family of related shapes, as an artist picks them
DEFAULT_TRAINING = ("jawOpen", "mouthSmileLeft", "eyeBlinkLeft", "mouthFunnel")
#: held-out shapes that move the same regions the same way as a training example
#: (the seed's held-out shapes are of this kind); the others have no relative among the
#: default training examples (a mirror image, or a different motion)
RELATIVES = {
    "mouthPucker": "mouthFunnel", "mouthStretchLeft": "mouthSmileLeft",
    "mouthDimpleLeft": "mouthSmileLeft", "mouthLowerDownLeft": "jawOpen",
    "mouthLowerDownRight": "jawOpen", "eyeSquintLeft": "eyeBlinkLeft",
    "mouthUpperUpLeft": "mouthSmileLeft",
}


@dataclass(frozen=True)
class Face:
    """Proportions of a procedural face (lengths in cm, feature positions in (u, v) units)."""

    width: float          # half width, cm
    height: float         # half height, cm
    depth: float          # bulge, cm
    eye_u: float          # eye centre, |u|
    eye_v: float
    eye_ru: float         # eye opening radii
    eye_rv: float
    mouth_v: float
    mouth_ru: float       # half width of the mouth slit
    mouth_rv: float       # half height of the slit
    nose: float           # nose bump, cm
    muzzle: float         # muzzle bump around the mouth, cm
    brow: float           # brow ridge, cm
    lip_band: float       # width of the lip band that curls, (u, v) units
    spacing: float        # triangulation spacing, (u, v) units
    layout: str           # "grid" or "hex"


HUMAN = Face(width=7.0, height=9.0, depth=5.0, eye_u=0.36, eye_v=0.22, eye_ru=0.13, eye_rv=0.045,
             mouth_v=-0.45, mouth_ru=0.26, mouth_rv=0.018, nose=1.6, muzzle=0.0, brow=0.3,
             lip_band=0.07, spacing=0.036, layout="grid")
CHARACTER = Face(width=8.5, height=8.0, depth=4.0, eye_u=0.33, eye_v=0.28, eye_ru=0.17, eye_rv=0.11,
                 mouth_v=-0.5, mouth_ru=0.40, mouth_rv=0.02, nose=0.5, muzzle=1.8, brow=0.8,
                 lip_band=0.09, spacing=0.0275, layout="hex")


def _gauss(u, v, u0, v0, su, sv):
    return np.exp(-((u - u0) / su) ** 2 - ((v - v0) / sv) ** 2)


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _surface(c: Face, u, v):
    """3D position of parameter points (u, v) on face `c` [shape=(n, 3)], cm."""
    z = c.depth * (1 - 0.45 * u ** 2 - 0.25 * v ** 2)
    z += c.nose * _gauss(u, v, 0.0, (c.eye_v + c.mouth_v) / 2, 0.12, 0.2)
    z += c.muzzle * _gauss(u, v, 0.0, c.mouth_v, 0.5, 0.32)
    z += c.brow * np.exp(-((v - (c.eye_v + c.eye_rv + 0.09)) / 0.08) ** 2) * _smoothstep(0.8, 0.5, np.abs(u))
    for s in (-1, 1):
        z -= 0.5 * _gauss(u, v, s * c.eye_u, c.eye_v, 1.7 * c.eye_ru, 2.4 * c.eye_rv)
    return np.stack([c.width * u, c.height * v, z], axis=1)


def _holes(c: Face):
    """(u0, v0, ru, rv) of the two eye openings and the mouth slit."""
    return [(-c.eye_u, c.eye_v, c.eye_ru, c.eye_rv), (c.eye_u, c.eye_v, c.eye_ru, c.eye_rv),
            (0.0, c.mouth_v, c.mouth_ru, c.mouth_rv)]


def _ellipse(u0, v0, ru, rv, spacing):
    # Ramanujan's perimeter; the two ends of the long axis are always samples (mouth corners)
    h = ((ru - rv) / (ru + rv)) ** 2
    perimeter = np.pi * (ru + rv) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h)))
    n = max(8, 2 * int(np.ceil(perimeter / spacing / 2)))
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([u0 + ru * np.cos(a), v0 + rv * np.sin(a)], axis=1)


def _parameter_points(c: Face, rng):
    h = c.spacing
    if c.layout == "grid":
        g = np.arange(-1.0, 1.0 + 1e-9, h)
        uu, vv = np.meshgrid(g, g)
        pts = np.stack([uu.ravel(), vv.ravel()], axis=1)
    else:
        rows = np.arange(-1.1, 1.1, h * np.sqrt(3) / 2)
        pts = np.concatenate([np.stack([np.arange(-1.1, 1.1, h) + (i % 2) * h / 2,
                                        np.full(len(np.arange(-1.1, 1.1, h)), r)], axis=1)
                              for i, r in enumerate(rows)])
        a = np.deg2rad(7.0)
        pts = pts @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        pts = pts + rng.uniform(-0.15 * h, 0.15 * h, pts.shape)
    n_outer = int(np.ceil(2 * np.pi / h))
    a = np.linspace(0, 2 * np.pi, n_outer, endpoint=False)
    outer = np.stack([np.cos(a), np.sin(a)], axis=1)
    rims = [_ellipse(*hole, 0.7 * h) for hole in _holes(c)]
    boundary = np.concatenate([outer] + rims)
    keep = np.linalg.norm(pts, axis=1) < 1 - 0.5 * h
    for (u0, v0, ru, rv) in _holes(c):
        keep &= ((pts[:, 0] - u0) / ru) ** 2 + ((pts[:, 1] - v0) / rv) ** 2 > 1
    d, _ = cKDTree(boundary).query(pts)
    keep &= d > 0.5 * h
    return np.concatenate([boundary, pts[keep]]), n_outer


def _triangulate(c: Face, uv, n_outer):
    tri = Delaunay(uv).simplices
    cen = uv[tri].mean(axis=1)
    keep = np.ones(len(tri), dtype=bool)
    for (u0, v0, ru, rv) in _holes(c):
        keep &= ((cen[:, 0] - u0) / ru) ** 2 + ((cen[:, 1] - v0) / rv) ** 2 > 1
    keep &= ~(tri < n_outer).all(axis=1)           # slivers along the outer circle
    tri = tri[keep]
    e1, e2 = uv[tri[:, 1]] - uv[tri[:, 0]], uv[tri[:, 2]] - uv[tri[:, 0]]
    flip = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]              # counter-clockwise: normals face +z
    used = np.unique(tri)
    remap = np.full(len(uv), -1)
    remap[used] = np.arange(len(used))
    return used, remap[tri]


def _eyeball(c: Face, side):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=2)
    r = 1.15 * c.width * c.eye_ru
    centre = _surface(c, np.array([side * c.eye_u]), np.array([c.eye_v]))[0] - [0, 0, 0.55 * r]
    return np.asarray(s.vertices) * r + centre, np.asarray(s.faces, dtype=np.int64)


def build_face(c: Face, *, seed=0):
    """Triangulate face `c`: face surface with eye holes and mouth slit, plus two eyeballs.

    Returns
    -------
    points : np.ndarray [shape=(V, 3)], cm
    triangles : np.ndarray [shape=(F, 3), int]
    uv : np.ndarray [shape=(V, 2)], parameter coordinates (eyeball vertices: their eye centre)
    part : np.ndarray [shape=(V,), int], 0 face, 1 left eyeball, 2 right eyeball
    """
    rng = np.random.default_rng(seed)
    uv, n_outer = _parameter_points(c, rng)
    used, tri = _triangulate(c, uv, n_outer)
    uv = uv[used]
    pts = [_surface(c, uv[:, 0], uv[:, 1])]
    tris, uvs, parts = [tri], [uv], [np.zeros(len(uv), dtype=np.int64)]
    n = len(uv)
    for part, side in ((1, 1), (2, -1)):
        p, t = _eyeball(c, side)
        pts.append(p)
        tris.append(t + n)
        uvs.append(np.tile([side * c.eye_u, c.eye_v], (len(p), 1)))
        parts.append(np.full(len(p), part))
        n += len(p)
    return np.concatenate(pts), np.concatenate(tris), np.concatenate(uvs), np.concatenate(parts)


# ----------------------------------------------------------------------------- expressions
def _lip_curl(c: Face, u, v, theta, which, direction=1.0):
    """Roll the upper or lower lip band about the lip line by up to `theta` radians.

    The band (``lip_band`` wide next to the slit) bends like a strip rolled onto a cylinder:
    its outer edge stays put and its slit edge turns by theta (tapered to 0 at the corners).
    `direction` +1 curls outward (+z), -1 inward. Returns displacements [shape=(n, 3)], cm.
    """
    out = np.zeros((len(u), 3))
    inside = np.abs(u) < c.mouth_ru
    half = c.mouth_rv * np.sqrt(np.clip(1 - (u / c.mouth_ru) ** 2, 0, 1))
    s = (v - (c.mouth_v + half)) if which == "upper" else ((c.mouth_v - half) - v)
    b = c.lip_band
    sel = inside & (s >= 0) & (s <= b)
    th = np.broadcast_to(np.asarray(theta, dtype=np.float64), u.shape)[sel] * (1 - (u[sel] / c.mouth_ru) ** 2)
    sigma = (b - s[sel]) * c.height                      # arc length from the band's fixed edge
    b_cm = b * c.height
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(th > 1e-9, b_cm / th, 0.0)
        phi = th * sigma / b_cm
        along = np.where(th > 1e-9, sigma - rho * np.sin(phi), 0.0)
        lift = np.where(th > 1e-9, rho * (1 - np.cos(phi)), 0.0)
    sign = 1.0 if which == "upper" else -1.0
    out[sel, 1] = sign * along
    out[sel, 2] = np.broadcast_to(np.asarray(direction, dtype=np.float64), u.shape)[sel] * lift
    return out


def _lid(c: Face, u, v, side, closure, *, upper=True, bulge=0.0):
    """Move the upper (or lower) lid of eye `side` by `closure` of the eye's opening height."""
    out = np.zeros((len(u), 3))
    eu = (u - side * c.eye_u) / c.eye_ru
    opening = 2 * c.eye_rv * np.sqrt(np.clip(1 - eu ** 2, 0, 1))           # (u, v) units
    rim = c.eye_v + (1 if upper else -1) * c.eye_rv * np.sqrt(np.clip(1 - eu ** 2, 0, 1))
    band = 1.3 * c.eye_rv + 0.05
    dist = (v - rim) if upper else (rim - v)
    fall = np.clip(1 - dist / band, 0, 1) ** 2 * (dist >= -1e-9) * (np.abs(eu) < 1)
    out[:, 1] = (-1 if upper else 1) * closure * opening * c.height * fall
    if bulge:
        out[:, 2] = bulge * np.sin(np.pi * np.clip(closure * fall, 0, 1)) * fall
    return out


def _side(name):
    return 1.0 if name.endswith("Left") else -1.0


def generic_expression(c: Face, name, points, uv, part):
    """Offsets [shape=(V, 3)] of expression `name` on face `c`, relative to its own features.

    Eyeball vertices (``part > 0``) never move.
    """
    u, v = uv[:, 0], uv[:, 1]
    s = c.width / 7.0                                   # amplitudes scale with the face
    d = np.zeros((len(u), 3))
    corner = lambda sd, su=0.2, sv=0.16: _gauss(u, v, sd * c.mouth_ru, c.mouth_v, su, sv)  # noqa: E731
    lips = _gauss(u, v, 0.0, c.mouth_v, 0.9 * c.mouth_ru, 0.12)
    brow_v = c.eye_v + c.eye_rv + 0.1
    if name == "jawOpen":
        th = np.deg2rad(16.0)
        tau = 0.35 * c.mouth_rv + 0.5 * np.maximum(0, np.abs(u) - c.mouth_ru)
        w = 1 / (1 + np.exp(-(c.mouth_v - v) / tau)) * _smoothstep(0.9, 0.55, np.abs(u))
        pivot = np.array([0.0, c.height * (c.mouth_v + 0.1), -0.4 * c.depth])
        rel = points - pivot
        rot = np.array([[1, 0, 0], [0, np.cos(th), -np.sin(th)], [0, np.sin(th), np.cos(th)]])
        d = w[:, None] * (rel @ rot.T - rel)
    elif name.startswith("mouthSmile"):
        sd = _side(name)
        d = 1.0 * s * corner(sd)[:, None] * np.array([0.4 * sd, 1.0, -0.3])
    elif name.startswith("mouthFrown"):
        sd = _side(name)
        d = 0.8 * s * corner(sd)[:, None] * np.array([0.1 * sd, -1.0, 0.0])
    elif name.startswith("mouthStretch"):
        sd = _side(name)
        d = 0.9 * s * corner(sd, 0.22, 0.18)[:, None] * np.array([1.0 * sd, -0.25, -0.2])
    elif name.startswith("mouthDimple"):
        sd = _side(name)
        d = 0.7 * s * corner(sd, 0.16, 0.14)[:, None] * np.array([0.3 * sd, 0.05, -0.8])
    elif name.startswith("mouthLowerDown"):
        sd = _side(name)
        lower = 1 / (1 + np.exp(-(c.mouth_v - v) / (0.35 * c.mouth_rv)))
        d[:, 1] = -0.7 * s * lower * _gauss(u, v, sd * 0.45 * c.mouth_ru, c.mouth_v - 0.05, 0.3, 0.12)
    elif name.startswith("mouthUpperUp"):
        sd = _side(name)
        upper = 1 / (1 + np.exp(-(v - c.mouth_v) / (0.35 * c.mouth_rv)))
        d[:, 1] = 0.6 * s * upper * _gauss(u, v, sd * 0.45 * c.mouth_ru, c.mouth_v + 0.05, 0.3, 0.12)
    elif name.startswith("eyeBlink"):
        sd = _side(name)
        d = _lid(c, u, v, sd, 0.85) + _lid(c, u, v, sd, 0.12, upper=False)
    elif name.startswith("eyeSquint"):
        sd = _side(name)
        d = _lid(c, u, v, sd, 0.25) + _lid(c, u, v, sd, 0.3, upper=False)
    elif name == "mouthFunnel":
        open_ = np.sign(v - c.mouth_v) * np.clip(1 - (u / c.mouth_ru) ** 2, 0, 1)
        d = s * lips[:, None] * np.stack([-0.35 * u / c.mouth_ru, 0.25 * open_, 0.9 * np.ones_like(u)], 1)
    elif name == "mouthPucker":
        d = s * lips[:, None] * np.stack([-0.6 * u / c.mouth_ru, np.zeros_like(u), 1.1 * np.ones_like(u)], 1)
    elif name == "browInnerUp":
        g = _gauss(u, v, 0.14, brow_v, 0.12, 0.1) + _gauss(u, v, -0.14, brow_v, 0.12, 0.1)
        d[:, 1] = 0.7 * s * g
    elif name == "cheekPuff":
        for sd in (-1, 1):
            g = _gauss(u, v, sd * 0.45, c.mouth_v + 0.12, 0.18, 0.2)
            d += s * g[:, None] * np.array([0.3 * sd, 0.0, 0.9])
    elif name == "mouthRollLower":
        d = _lip_curl(c, u, v, np.deg2rad(70.0), "lower", direction=-1.0)
    else:
        raise KeyError(f"unknown demo expression {name!r}")
    d[part > 0] = 0.0
    return d


#: lip curl (degrees, + outward, - inward) this character adds, per expression:
#: (upper lip, lower lip). Its lips roll out when the mouth opens or pushes forward and roll
#: in (a tight-lipped grin) when the corners pull back.
_CURL = {"mouthFunnel": (150.0, 150.0), "mouthPucker": (110.0, 110.0), "jawOpen": (0.0, 45.0),
         "mouthSmileLeft": (-130.0, -130.0), "mouthSmileRight": (-130.0, -130.0),
         "mouthStretchLeft": (-110.0, -110.0), "mouthDimpleLeft": (-60.0, -60.0),
         "mouthLowerDownLeft": (0.0, 35.0), "mouthLowerDownRight": (0.0, 35.0),
         "mouthUpperUpLeft": (60.0, 0.0)}


def artist_expression(c: Face, name, points, uv, part):
    """The artist's sculpt of `name` on the character: generic motion plus individuality.

    See the module docstring for the individuality. Returns offsets [shape=(V, 3)].
    """
    u, v = uv[:, 0], uv[:, 1]
    s = c.width / 7.0
    if name.startswith("mouthSmile"):
        sd = _side(name)
        corner = _gauss(u, v, sd * c.mouth_ru, c.mouth_v, 0.2, 0.16)
        if sd > 0:      # the left corner and cheek rise much more and barely widen: asymmetric
            wide = _gauss(u, v, sd * c.mouth_ru, c.mouth_v + 0.04, 0.26, 0.24)
            d = 1.35 * s * wide[:, None] * np.array([0.15 * sd, 1.0, -0.2])
        else:           # the right corner lifts less and dimples in
            d = 0.75 * s * corner[:, None] * np.array([0.2 * sd, 1.0, -0.6])
    elif name.startswith("mouthStretch"):
        sd = _side(name)
        corner = _gauss(u, v, sd * c.mouth_ru, c.mouth_v, 0.22, 0.18)
        d = 0.9 * s * corner[:, None] * np.array([0.45 * sd, -0.25, -0.2])   # lips curl, stretch less
    elif name.startswith("mouthDimple"):
        sd = _side(name)
        corner = _gauss(u, v, sd * c.mouth_ru, c.mouth_v, 0.16, 0.14)
        d = 0.7 * s * corner[:, None] * np.array([0.15 * sd, 0.2, -1.3])     # a deep dimple
    elif name.startswith("eyeBlink") or name.startswith("eyeSquint"):
        sd = _side(name)
        bulge = 0.35 * c.width * c.eye_ru                  # the lid rides over the big eyeball
        upper, lower = (0.88, 0.1) if name.startswith("eyeBlink") else (0.3, 0.3)
        d = _lid(c, u, v, sd, upper, bulge=bulge) + _lid(c, u, v, sd, lower, upper=False, bulge=0.5 * bulge)
    else:
        d = generic_expression(c, name, points, uv, part)
    return d + _curl_of(c, {name: 1.0}, uv, part)


def _curl_of(c: Face, weights, uv, part):
    """The lip curl of a weighted mix of expressions: curl angles add up with the weights."""
    u, v = uv[:, 0], uv[:, 1]
    d = np.zeros((len(u), 3))
    for lip, i in (("upper", 0), ("lower", 1)):
        theta = np.zeros(len(u))
        for name, w in weights.items():
            if name not in _CURL:
                continue
            side_w = 1.0
            if name.endswith("Left") or name.endswith("Right"):
                side_w = np.clip(0.5 + 0.5 * _side(name) * u / c.mouth_ru, 0, 1)
            theta = theta + w * np.deg2rad(_CURL[name][i]) * side_w
        d += _lip_curl(c, u, v, np.abs(theta), lip, np.where(theta < 0, -1.0, 1.0))
    d[part > 0] = 0.0
    return d


def artist_combination(c: Face, weights, points, uv, part):
    """The artist's sculpt of a mix of expressions, e.g. ``{"mouthFunnel": .5, "mouthSmileLeft": .5}``.

    The character's rules applied to the mix: motions add up with the weights and so do the
    lip curl angles (an in-between of an outward and an inward curl is a smaller curl, not a
    fold). Returns offsets [shape=(V, 3)].
    """
    d = np.zeros((len(points), 3))
    for name, w in weights.items():
        d += w * (artist_expression(c, name, points, uv, part) - _curl_of(c, {name: 1.0}, uv, part))
    return d + _curl_of(c, weights, uv, part)


#: mixes of training examples, as a rig combines shapes (the seed's fig. 3.5 "extreme"
#: expressions): the individuality of the parts must be blended, not picked
COMBINATIONS = (
    {"mouthFunnel": 0.5, "mouthSmileLeft": 0.5},
    {"mouthFunnel": 0.8, "mouthSmileLeft": 0.8},
    {"mouthFunnel": 1.0, "mouthSmileLeft": 1.0},
    {"jawOpen": 1.0, "mouthFunnel": 1.0},
    {"jawOpen": 1.0, "mouthFunnel": 1.0, "mouthSmileLeft": 1.0},
    {"eyeBlinkLeft": 1.0, "mouthSmileLeft": 1.0},
)


# ----------------------------------------------------------------------------- markers, regions
def _landmarks(c: Face):
    """Named feature points in (u, v) that an artist would click on both faces."""
    pts = {}
    for sd, tag in ((1, "L"), (-1, "R")):
        pts[f"eye_outer_{tag}"] = (sd * (c.eye_u + c.eye_ru), c.eye_v)
        pts[f"eye_inner_{tag}"] = (sd * (c.eye_u - c.eye_ru), c.eye_v)
        pts[f"eye_top_{tag}"] = (sd * c.eye_u, c.eye_v + c.eye_rv)
        pts[f"eye_bottom_{tag}"] = (sd * c.eye_u, c.eye_v - c.eye_rv)
        pts[f"mouth_corner_{tag}"] = (sd * c.mouth_ru, c.mouth_v)
        pts[f"brow_{tag}"] = (sd * c.eye_u, c.eye_v + c.eye_rv + 0.1)
        pts[f"cheek_{tag}"] = (sd * 0.5, (c.eye_v + c.mouth_v) / 2)
        pts[f"jaw_{tag}"] = (sd * 0.5, c.mouth_v - 0.3)
        pts[f"temple_{tag}"] = (sd * 0.92, 0.3)
    pts["mouth_top"] = (0.0, c.mouth_v + c.mouth_rv)
    pts["mouth_bottom"] = (0.0, c.mouth_v - c.mouth_rv)
    pts["nose"] = (0.0, (c.eye_v + c.mouth_v) / 2)
    pts["chin"] = (0.0, -0.92)
    pts["forehead"] = (0.0, 0.92)
    return pts


def landmark_markers(c_source, uv_source, part_source, c_target, uv_target, part_target):
    """Marker vertex pairs ``(source_vertex, target_vertex)`` at matching facial landmarks.

    Returns
    -------
    markers : np.ndarray [shape=(K, 2), int]
    names : list of str
    """
    ls, lt = _landmarks(c_source), _landmarks(c_target)
    ts = cKDTree(np.where(part_source[:, None] == 0, uv_source, 1e3))
    tt = cKDTree(np.where(part_target[:, None] == 0, uv_target, 1e3))
    names = sorted(ls)
    m = np.array([[ts.query(ls[n])[1], tt.query(lt[n])[1]] for n in names], dtype=np.int64)
    return m, names


#: names of the hand-made regions (:func:`hand_regions`)
HAND_REGION_NAMES = ("eyeball_L", "eyeball_R", "brow_L", "brow_R", "eye_L", "eye_R", "nose",
                     "cheek_L", "cheek_R", "upper_lip", "lower_lip_chin")


def hand_regions(c: Face, triangles, uv, part):
    """Regions an artist might draw by hand (the seed's "regions defined subjectively").

    Returns
    -------
    labels : np.ndarray [shape=(F,), int], indices into :data:`HAND_REGION_NAMES`
    """
    t = np.asarray(triangles)
    cu, cv = uv[t].mean(axis=1).T
    tp = part[t[:, 0]]
    lab = np.empty(len(t), dtype=np.int64)
    left = cu >= 0
    brow = cv > c.eye_v + c.eye_rv + 0.05
    eye = ((np.abs(cu) - c.eye_u) / (1.8 * c.eye_ru)) ** 2 + ((cv - c.eye_v) / (2.2 * c.eye_rv + 0.04)) ** 2 < 1
    mouth = ((cu / (c.mouth_ru + 0.12)) ** 2 + ((cv - c.mouth_v) / 0.22) ** 2 < 1) | (cv < c.mouth_v)
    nose = (np.abs(cu) < 0.18) & (cv > c.mouth_v) & ~brow
    lab[:] = np.where(left, 7, 8)                                  # cheeks by default
    lab[nose] = 6
    lab[brow] = np.where(left, 2, 3)[brow]
    lab[eye] = np.where(left, 4, 5)[eye]
    lab[mouth] = np.where(cv >= c.mouth_v, 9, 10)[mouth]
    lab[tp == 1] = 0
    lab[tp == 2] = 1
    return lab


def make_demo(*, seed=0, source: Face = HUMAN, target: Face = CHARACTER, target_spacing=None):
    """Everything the Character Transfer demo needs, deterministically from `seed`.

    Parameters
    ----------
    seed : int
        Jitter of the target's triangulation.
    source, target : Face
    target_spacing : float or None
        Override the target's triangulation spacing (smaller: more vertices; the benchmark
        uses it for a 100K-vertex target).

    Returns
    -------
    dict with
        ``source_points`` (Vs, 3), ``source_triangles`` (Fs, 3), ``names`` (16 ARKit names),
        ``source_offsets`` (16, Vs, 3), ``target_points`` (Vt, 3), ``target_triangles`` (Ft, 3),
        ``artist_offsets`` (16, Vt, 3) (every expression: 4 are training, the rest ground
        truth), ``markers`` (K, 2), ``marker_names``, ``hand_regions`` (Ft,),
        ``hand_region_names``, ``target_uv`` (Vt, 2), ``target_part`` (Vt,).
    """
    if target_spacing is not None:
        target = replace(target, spacing=float(target_spacing))
    sp_, st, suv, spart = build_face(source, seed=seed)
    tp, tt, tuv, tpart = build_face(target, seed=seed)
    names = list(EXPRESSIONS)
    src_off = np.stack([generic_expression(source, n, sp_, suv, spart) for n in names])
    art_off = np.stack([artist_expression(target, n, tp, tuv, tpart) for n in names])
    markers, marker_names = landmark_markers(source, suv, spart, target, tuv, tpart)
    return {
        "source_points": sp_, "source_triangles": st, "names": names, "source_offsets": src_off,
        "target_points": tp, "target_triangles": tt, "artist_offsets": art_off,
        "markers": markers, "marker_names": marker_names,
        "hand_regions": hand_regions(target, tt, tuv, tpart), "hand_region_names": list(HAND_REGION_NAMES),
        "target_uv": tuv, "target_part": tpart,
    }
