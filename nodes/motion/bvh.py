"""BVH motion files: read any channel layout into quaternions once, write them back.

A BVH file (Biovision hierarchy) lists a joint tree with per-joint OFFSET and CHANNELS and
then one line of channel values per frame. kagura converts Euler channels to unit
quaternions at load (rotation order = the order the rotation channels are listed, applied
as intrinsic rotations, i.e. ``R = R_c1 R_c2 R_c3``), keeps the channel layout, end sites
and frame time in ``meta`` and writes the same layout back, so a file read and written by
kagura differs from the original only by float formatting (and by the choice between equal
Euler triples, see :func:`write_bvh`).

Position channels are absolute, the convention Blender's and MotionBuilder's importers and
the CMU and Bandai Namco files share: the root's give its world position, a non-root joint's
give its offset from its parent at that frame (replacing its OFFSET), and an axis a joint
lists no channel for is 0 (Blender's reading). OFFSETs are the rest skeleton. Joints that
translate keep their per-frame offsets in the clip's ``translations``.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from kagura.runner.errors import InputError
from kagura.nodes.core import quat
from .skeleton import local_translations

__all__ = ["read_bvh", "write_bvh", "euler_channels"]

_ROT = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}
_POS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}
_DEFAULT_ROOT = ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
_DEFAULT_JOINT = ["Zrotation", "Yrotation", "Xrotation"]


class _Tokens:
    """Whitespace tokens with their line numbers, for errors that name the line."""

    def __init__(self, lines, path):
        self.items = [(tok, n + 1) for n, line in enumerate(lines) for tok in line.split()]
        self.pos = 0
        self.path = path

    def error(self, msg, line=None):
        if line is None:
            line = self.items[min(self.pos, len(self.items) - 1)][1] if self.items else 1
        return InputError(f"{self.path}:{line}: {msg}")

    def next(self, what):
        if self.pos >= len(self.items):
            last = self.items[-1][1] if self.items else 1
            raise self.error(f"file ended while reading {what}", last)
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word):
        tok, line = self.next(repr(word))
        if tok != word:
            if self.pos == 1:
                # the first word says whether this is a BVH file at all: one that is not (a link
                # to another file) is named, never quoted
                raise self.error(f"not a BVH file: it must start with {word!r}", line)
            raise self.error(f"expected {word!r}, found {tok!r}", line)
        return line

    def number(self, what):
        tok, line = self.next(what)
        try:
            return float(tok)
        except ValueError:
            raise self.error(f"{what} must be a number, found {tok!r}", line) from None

    def peek(self):
        return self.items[self.pos][0] if self.pos < len(self.items) else None


def _parse_joint(tk: _Tokens, name: str, parent: int, out: dict) -> None:
    j = len(out["names"])
    out["names"].append(name)
    out["parents"].append(parent)
    tk.expect("{")
    tk.expect("OFFSET")
    out["offsets"].append([tk.number(f"OFFSET of joint {name!r}") for _ in range(3)])
    channels = []
    if tk.peek() == "CHANNELS":
        _, line = tk.next("CHANNELS")
        n = tk.number(f"channel count of joint {name!r}")
        if n != int(n) or not 0 <= n <= 6:
            raise tk.error(f"joint {name!r}: channel count must be 0..6, found {n:g}", line)
        for _ in range(int(n)):
            tok, cline = tk.next(f"channels of joint {name!r}")
            if tok not in _ROT and tok not in _POS:
                raise tk.error(f"joint {name!r} declares CHANNELS {int(n)} but {tok!r} is not a channel "
                               f"name (Xposition ... Zrotation): wrong channel count?", cline)
            channels.append(tok)
        if len(set(channels)) != len(channels):
            raise tk.error(f"joint {name!r} lists a channel twice: {channels}", line)
        n_rot = sum(c in _ROT for c in channels)
        if n_rot not in (0, 3):
            raise tk.error(f"joint {name!r} has {n_rot} rotation channels; kagura reads joints with "
                           f"0 or 3 (one full Euler triple)", line)
    out["channels"].append(channels)
    while True:
        tok, line = tk.next(f"the body of joint {name!r}")
        if tok == "}":
            return
        if tok == "JOINT":
            child, _ = tk.next("a joint name")
            _parse_joint(tk, child, j, out)
        elif tok == "End":
            tk.expect("Site")
            tk.expect("{")
            tk.expect("OFFSET")
            out["end_sites"][name] = [tk.number(f"End Site OFFSET of joint {name!r}") for _ in range(3)]
            tk.expect("}")
        else:
            raise tk.error(f"unexpected {tok!r} in joint {name!r} (expected JOINT, End Site or '}}'), "
                           f"wrong channel count?", line)


def _fps_from_frame_time(ft: float) -> float:
    fps = 1.0 / ft
    # Headers round the frame time to 6 decimals (0.016667 for 60 fps): snap to the integer
    # rate it was written from.
    return float(round(fps)) if abs(fps - round(fps)) < 1e-3 * fps else fps


def read_bvh(path, name: str | None = None) -> dict:
    """Read a BVH file.

    Parameters
    ----------
    path : str or Path
    name : str or None
        Clip name (default: the file stem).

    Returns
    -------
    fields : dict
        The fields of a ``MotionClip``: ``name, joint_names, parents [shape=(J,)],
        offsets [shape=(J, 3)], root_translation [shape=(T, 3)], rotations [shape=(T, J, 4)]
        (float64, wxyz), fps, meta, translations`` with ``meta = {"channels": [[...] per
        joint], "end_sites": {joint: [x, y, z]}, "frame_time": float, "source": str}`` and
        ``translations`` [shape=(T, J, 3)] the per-frame local offsets when non-root joints
        carry position channels (else None).

    Raises
    ------
    InputError
        Naming the file and line: a channel count that does not match the channel names or
        the values per frame, a truncated MOTION block, a non-numeric value, zero frames.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise InputError(f"{path}: cannot read BVH file ({e.strerror})") from None
    lines = text.splitlines()
    motion_at = next((i for i, l in enumerate(lines) if l.strip() == "MOTION"), None)
    head = lines if motion_at is None else lines[:motion_at]
    tk = _Tokens(head, path)
    tk.expect("HIERARCHY")
    tok, line = tk.next("ROOT")
    if tok != "ROOT":
        raise tk.error(f"expected ROOT, found {tok!r}", line)
    root_name, _ = tk.next("the root joint's name")
    skel = {"names": [], "parents": [], "offsets": [], "channels": [], "end_sites": {}}
    _parse_joint(tk, root_name, -1, skel)
    if tk.peek() is not None:
        tok, line = tk.next("")
        raise tk.error(f"unexpected {tok!r} after the joint hierarchy (a second ROOT is not supported)", line)
    if motion_at is None:
        raise InputError(f"{path}: no MOTION block after the hierarchy (line {len(lines)})")

    def header(k, label):
        if k >= len(lines):
            raise InputError(f"{path}:{len(lines)}: file ended before the {label!r} line of the MOTION block")
        m = re.fullmatch(rf"\s*{label}:?\s*(\S+)\s*", lines[k])
        if not m:
            raise InputError(f"{path}:{k + 1}: expected '{label}: <number>', found {lines[k].strip()!r}")
        try:
            return float(m.group(1))
        except ValueError:
            raise InputError(f"{path}:{k + 1}: {label} must be a number, found {m.group(1)!r}") from None

    n_frames = header(motion_at + 1, "Frames")
    frame_time = header(motion_at + 2, "Frame Time")
    if n_frames != int(n_frames) or n_frames < 0:
        raise InputError(f"{path}:{motion_at + 2}: Frames must be a whole number, found {n_frames:g}")
    n_frames = int(n_frames)
    if n_frames == 0:
        raise InputError(f"{path}:{motion_at + 2}: the clip has zero frames")
    if not frame_time > 0:
        raise InputError(f"{path}:{motion_at + 3}: Frame Time must be positive, found {frame_time:g}")
    first = motion_at + 3
    body = [(k + 1, l) for k, l in enumerate(lines[first:], start=first) if l.strip()]
    if len(body) < n_frames:
        last = body[-1][0] if body else first
        raise InputError(f"{path}:{last}: truncated MOTION block: the header declares {n_frames} frames "
                         f"but the file holds {len(body)}")
    if len(body) > n_frames:
        raise InputError(f"{path}:{body[n_frames][0]}: the MOTION block holds more lines than the "
                         f"{n_frames} frames its header declares")
    n_ch = sum(len(c) for c in skel["channels"])
    rows = [l.split() for _, l in body]
    for f, r in enumerate(rows):
        if len(r) != n_ch:
            raise InputError(f"{path}:{body[f][0]}: frame {f} has {len(r)} values but the hierarchy "
                             f"declares {n_ch} channels")
    try:
        values = np.array(rows, dtype=float)
    except ValueError:
        for f, r in enumerate(rows):
            for c, v in enumerate(r):
                try:
                    float(v)
                except ValueError:
                    raise InputError(f"{path}:{body[f][0]}: frame {f}, channel {c}: {v!r} is not a number") from None
        raise
    if not np.isfinite(values).all():
        f, c = np.argwhere(~np.isfinite(values))[0]
        raise InputError(f"{path}:{body[f][0]}: frame {f}, channel {c} is {values[f, c]} (not finite)")
    return _to_fields(path, name, skel, values, frame_time)


def _to_fields(path, name, skel, values, frame_time) -> dict:
    J = len(skel["names"])
    T = len(values)
    offsets = np.array(skel["offsets"], dtype=float)
    rotations = np.empty((T, J, 4))
    local = np.broadcast_to(offsets, (T, J, 3)).copy()
    moving = False
    col = 0
    for j, chans in enumerate(skel["channels"]):
        block = values[:, col:col + len(chans)]
        col += len(chans)
        rot_cols = [k for k, c in enumerate(chans) if c in _ROT]
        if rot_cols:
            order = "".join(_ROT[chans[k]] for k in rot_cols)
            rotations[:, j] = quat.from_euler(block[:, rot_cols], order, degrees=True)
        else:
            rotations[:, j] = quat.identity()
        pos_cols = [(k, _POS[c]) for k, c in enumerate(chans) if c in _POS]
        if pos_cols:
            local[:, j] = 0.0
            for k, axis in pos_cols:
                local[:, j, axis] = block[:, k]
            moving |= j > 0
    meta = {"channels": skel["channels"], "end_sites": skel["end_sites"], "frame_time": float(frame_time),
            "source": str(path)}
    return {"name": name or path.stem, "joint_names": skel["names"],
            "parents": np.array(skel["parents"], dtype=np.int64), "offsets": offsets,
            "root_translation": local[:, 0].copy(), "rotations": rotations,
            "fps": _fps_from_frame_time(frame_time), "meta": meta,
            "translations": local if moving else None}


def euler_channels(rotations: np.ndarray, order: str) -> np.ndarray:
    """Euler angles in degrees for BVH channels, continuous over time.

    Parameters
    ----------
    rotations : np.ndarray [shape=(T, 4)]
    order : str
        Intrinsic order, e.g. ``"ZYX"``.

    Returns
    -------
    angles : np.ndarray [shape=(T, 3)]
        Per frame the Euler triple (of the two equal ones a Tait-Bryan order has, and of the
        360-degree shifts) closest to the previous frame's, so the curves have no wraps; the
        first frame uses the principal triple.
    """
    e = quat.to_euler(rotations, order, degrees=True)
    if len(e) < 2:
        return e
    proper = order[0] == order[2]
    # The twin triple: (a + 180, 180 - b, c + 180) for Tait-Bryan, (a + 180, -b, c + 180)
    # for proper Euler orders.
    twin = np.stack([e[:, 0] + 180.0, (-e[:, 1]) if proper else (180.0 - e[:, 1]), e[:, 2] + 180.0], axis=1)
    out = np.empty_like(e)
    out[0] = e[0]
    for t in range(1, len(e)):
        best, cost = None, np.inf
        for cand in (e[t], twin[t]):
            c = cand + 360.0 * np.round((out[t - 1] - cand) / 360.0)
            d = float(np.sum((c - out[t - 1]) ** 2))
            if d < cost:
                best, cost = c, d
        out[t] = best
    return out


def _with_positions(chans: list, local: np.ndarray, offset: np.ndarray) -> list:
    """A joint's channel list, with Xposition Yposition Zposition put in front of it when the
    joint's local offsets [shape=(T, 3)] are not what its channels would read back as (a
    translating joint without position channels, or with only some: an axis without a
    channel reads as 0)."""
    have = {_POS[c] for c in chans if c in _POS}
    reads_as = np.array([local[:, a] if a in have else (np.full(len(local), offset[a]) if not have else 0.0 * local[:, a])
                         for a in range(3)]).T
    if np.abs(reads_as - local).max(initial=0.0) <= 1e-9 * max(1.0, float(np.abs(local).max(initial=0.0))):
        return list(chans)
    return [c for c in ("Xposition", "Yposition", "Zposition") if _POS[c] not in have] + list(chans)


def write_bvh(clip, path, precision: int = 6) -> None:
    """Write a clip as BVH text.

    Parameters
    ----------
    clip : MotionClip-like
        Channel layout, end sites and frame time come from ``clip.meta`` when present
        (a clip read by :func:`read_bvh`); otherwise root ``Xposition Yposition Zposition
        Zrotation Yrotation Xrotation``, joints ``Zrotation Yrotation Xrotation``, an End
        Site on every leaf and frame time ``1 / fps``. A joint whose local offsets
        (``translations``, the root's ``root_translation``) are not what its channels would
        read back as gets Xposition Yposition Zposition channels, so nothing is dropped.
    path : str or Path
        Written as given (callers that need atomic writes pass a temporary path).
    precision : int
        Decimals per value. 6 keeps rotations to 1e-6 degrees.

    Notes
    -----
    A joint's rotation is written with the Euler triple closest to the previous frame's
    (:func:`euler_channels`), so curves stay continuous; a source file that used the twin
    triple or angles beyond 180 degrees reads back as the same rotations with different
    numbers.
    """
    names = list(clip.joint_names)
    J = len(names)
    T = len(clip.rotations)
    meta = clip.meta or {}
    channels = meta.get("channels")
    if channels is None or len(channels) != J:
        channels = [_DEFAULT_ROOT] + [_DEFAULT_JOINT] * (J - 1)
    offsets = np.asarray(clip.offsets, dtype=float)
    local = local_translations(clip)
    local = np.broadcast_to(offsets, (T, J, 3)).copy() if local is None else local.copy()
    local[:, 0] = clip.root_translation
    channels = [_with_positions(chans, local[:, j], offsets[j]) for j, chans in enumerate(channels)]
    parents = np.asarray(clip.parents)
    children = [[] for _ in range(J)]
    for j in range(1, J):
        children[parents[j]].append(j)
    end_sites = meta.get("end_sites")
    if end_sites is None:
        end_sites = {names[j]: [0.0, 0.0, 0.0] for j in range(J) if not children[j]}
    fmt = f"{{:.{precision}f}}"

    lines = ["HIERARCHY"]

    def emit(j, depth):
        pad = "\t" * depth
        lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {names[j]}")
        lines.append(pad + "{")
        lines.append(f"{pad}\tOFFSET " + " ".join(fmt.format(v) for v in offsets[j]))
        if channels[j]:
            lines.append(f"{pad}\tCHANNELS {len(channels[j])} " + " ".join(channels[j]))
        for c in children[j]:
            emit(c, depth + 1)
        if names[j] in end_sites:
            lines.extend([f"{pad}\tEnd Site", pad + "\t{",
                      f"{pad}\t\tOFFSET " + " ".join(fmt.format(v) for v in end_sites[names[j]]),
                          pad + "\t}"])
        lines.append(pad + "}")

    emit(0, 0)
    ft = meta.get("frame_time")
    if ft is None or abs(_fps_from_frame_time(ft) - clip.fps) > 1e-6 * clip.fps:
        ft = 1.0 / clip.fps
    cols = []
    for j, chans in enumerate(channels):
        rot_idx = [k for k, c in enumerate(chans) if c in _ROT]
        eul = euler_channels(np.asarray(clip.rotations[:, j]), "".join(_ROT[chans[k]] for k in rot_idx)) \
            if rot_idx else None
        r = 0
        for c in chans:
            if c in _ROT:
                cols.append(eul[:, r])
                r += 1
            else:
                cols.append(local[:, j, _POS[c]])
    values = np.stack(cols, axis=1) if cols else np.zeros((T, 0))
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {ft:.6f}" if abs(ft - round(ft, 6)) < 1e-12 else f"Frame Time: {ft!r}"]
    # Rounding first and adding 0.0 turns -0.0 into 0.0, so "-0.000000" never appears.
    values = np.round(values, precision) + 0.0
    row = " ".join([fmt] * values.shape[1])
    lines += [row.format(*v) for v in values]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
