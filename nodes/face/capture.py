"""Reading facial captures: Live Link Face CSV, a plain CSV of named weights, a USD SkelAnimation.

Every reader returns ``(fps, channels, values, meta)``: `values` [shape=(T, C), float32] are
the channels sampled at frame ``i`` = time ``i / fps`` after the first frame; ARKit names
are spelled as in :data:`kagura.nodes.face.arkit.ARKIT_52` whatever case the file used;
head and eye angles are in degrees.

Live Link Face (Epic Games' iPhone app) writes ``Timecode, BlendshapeCount (or
BlendShapeCount), <52 shapes>, HeadYaw, HeadPitch, HeadRoll, <6 eye angles>``; header
spelling and column order differ between app versions, so columns are mapped by name.
The timecode is ``HH:MM:SS:FF.mmm``: frame ``FF`` of the second plus a thousandth-of-a-
frame fraction. Each row is one captured frame. The phone's capture clock drifts against
the timecode clock (the shared sample runs at 59.87 frames per timecode second, so ``FF``
skips a value every ~10 s while the row-to-row step stays 1.002 frames): a row step below
1.5 frames is one frame; a larger step is a gap of ``round(step) - 1`` dropped frames,
which are filled by linear interpolation (``on_gap="interpolate"``) or refused
(``"error"``). Rows are never resampled to the timecode clock, so a take keeps its frame
count; the measured rate is reported in ``meta["timecode_fps"]``.
"""
from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np

from kagura.runner.errors import InputError
from .arkit import ARKIT_52, EYE_CHANNELS, HEAD_CHANNELS, canonical_name

__all__ = ["read_livelink_csv", "write_livelink_csv", "read_weights_csv", "read_usd_weights", "read_capture",
           "parse_timecode", "STANDARD_RATES"]

#: frame rates a Live Link Face timecode may run at; the rate is the smallest above max(FF)
STANDARD_RATES = (24, 25, 30, 48, 50, 60, 100, 120)
_TC = re.compile(r"^(\d{1,2}):(\d{2}):(\d{2})[:;](\d{1,3})(?:\.(\d+))?$")


def _first_not_increasing(steps: np.ndarray):
    """Index i of the first step values[i] -> values[i + 1] that does not increase, or None."""
    bad = np.flatnonzero(steps <= 0)
    return int(bad[0]) if len(bad) else None


def parse_timecode(text: str) -> tuple[int, int, int, int, float]:
    """``HH:MM:SS:FF.mmm`` -> (hours, minutes, seconds, frame, fraction of a frame).

    Raises ValueError on any other form.
    """
    m = _TC.match(text.strip())
    if not m:
        raise ValueError(f"timecode {text!r} is not HH:MM:SS:FF.mmm")
    h, mi, s, f, frac = m.groups()
    return int(h), int(mi), int(s), int(f), float(f"0.{frac}") if frac else 0.0


def _csv_rows(path, what):
    """Non-empty rows of a CSV file (BOM tolerated); unreadable files are an InputError."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            return [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read {what} ({exc})") from None


def _float_cells(rows, cols, names, path, first_line):
    """Rows of the chosen columns as float64; a clear error for empty, text or NaN cells."""
    out = np.empty((len(rows), len(cols)))
    for r, row in enumerate(rows):
        line = first_line + r
        if len(row) <= max(cols):
            raise InputError(f"{path}: line {line} has {len(row)} fields; the header has more "
                             f"(column {names[int(np.argmax(np.array(cols) >= len(row)))]!r} is missing)")
        for j, c in enumerate(cols):
            cell = row[c].strip()
            try:
                v = float(cell)
            except ValueError:
                raise InputError(f"{path}: line {line}, column {names[j]!r}: {cell!r} is not a number") from None
            if not np.isfinite(v):
                raise InputError(f"{path}: line {line}, column {names[j]!r} is {cell} "
                                 "(NaN or infinite values are not accepted; fix or drop the row)")
            out[r, j] = v
    return out


def _fill_gaps(values, steps, on_gap, path, lines, fps):
    """Insert linearly interpolated frames where a step spans more than one frame."""
    gaps = [(int(i), int(round(s)) - 1) for i, s in enumerate(steps) if s >= 1.5]
    if not gaps:
        return values, []
    desc = ", ".join(f"{n} after line {lines[i]}" for i, n in gaps[:5]) + (" ..." if len(gaps) > 5 else "")
    if on_gap == "error":
        raise InputError(f"{path}: {sum(n for _, n in gaps)} dropped frame(s) at {fps:g} fps: {desc}")
    pieces, last = [], 0
    for i, n in gaps:
        pieces.append(values[last:i + 1])
        a, b = values[i], values[i + 1]
        w = (np.arange(1, n + 1) / (n + 1))[:, None]
        pieces.append(a + (b - a) * w)
        last = i + 1
    pieces.append(values[last:])
    return np.concatenate(pieces), [{"after_line": int(lines[i]), "frames": n} for i, n in gaps]


def read_livelink_csv(path, *, fps: float | None = None, head_units: str = "radians",
                      on_gap: str = "interpolate"):
    """Read a Live Link Face CSV export (module docstring for the format).

    Parameters
    ----------
    path : str or Path
    fps : float or None
        capture rate; None infers it from the timecode (the smallest of
        :data:`STANDARD_RATES` above the largest frame number, so a take shorter than
        a second needs it given).
    head_units : {"radians", "degrees"}
        unit of the head and eye angle columns in the file (Live Link Face: radians).
    on_gap : {"interpolate", "error"}
        what to do with dropped frames.

    Returns
    -------
    fps : float
    channels : list of str
        ARKIT_52, then HEAD_CHANNELS, then EYE_CHANNELS.
    values : np.ndarray [shape=(T, 61), float32]
    meta : dict
        ``timecode_start``, ``timecode_fps`` (measured), ``dropped`` (list of gaps), ``source``.

    Raises
    ------
    InputError
        missing columns (all are listed), unparsable or non-increasing timecodes, empty,
        non-numeric or NaN cells: each names the line and column.
    """
    path = Path(path)
    rows = _csv_rows(path, "capture CSV")
    if len(rows) < 2:
        raise InputError(f"{path}: no frames (a header and at least one row are needed)")
    header = rows[0]
    by_name = {}
    for i, h in enumerate(header):
        c = canonical_name(h)
        if c is not None:
            by_name.setdefault(c, i)
    tc_col = next((i for i, h in enumerate(header) if h.strip().lower() == "timecode"), None)
    wanted = ARKIT_52 + HEAD_CHANNELS + EYE_CHANNELS
    missing = [n for n in wanted if n not in by_name]
    if tc_col is None:
        missing.insert(0, "Timecode")
    if missing:
        raise InputError(f"{path}: line 1: the header lacks {len(missing)} Live Link Face column(s): "
                         f"{', '.join(missing)}")
    body = rows[1:]
    vals = _float_cells(body, [by_name[n] for n in wanted], wanted, path, 2)
    stamps = []
    for r, row in enumerate(body):
        try:
            stamps.append(parse_timecode(row[tc_col]))
        except ValueError as exc:
            raise InputError(f"{path}: line {r + 2}: {exc}") from None
    st = np.array(stamps, dtype=np.float64)
    if fps is None:
        top = st[:, 3].max()
        fps = float(next((r for r in STANDARD_RATES if r > top), top + 1))
    frames = ((st[:, 0] * 60 + st[:, 1]) * 60 + st[:, 2]) * fps + st[:, 3] + st[:, 4]
    steps = np.diff(frames)
    if (i := _first_not_increasing(steps)) is not None:
        raise InputError(f"{path}: line {i + 3}: timecode {body[i + 1][tc_col]} is not after line "
                         f"{i + 2}'s {body[i][tc_col]} (timecodes must increase)")
    if head_units == "radians":
        vals[:, len(ARKIT_52):] = np.degrees(vals[:, len(ARKIT_52):])
    elif head_units != "degrees":
        raise InputError(f"{path}: head_units must be 'radians' or 'degrees', got {head_units!r}")
    vals, dropped = _fill_gaps(vals, steps, on_gap, path, np.arange(2, len(body) + 2), fps)
    span = (frames[-1] - frames[0]) / fps
    meta = {"source": str(path), "format": "livelinkface", "timecode_start": body[0][tc_col].strip(),
            "timecode_fps": float((len(vals) - 1) / span) if span > 0 else float(fps),
            "dropped": dropped, "rows": len(body)}
    return float(fps), list(wanted), vals.astype(np.float32), meta


def read_weights_csv(path, *, time_column: str = "time", fps: float | None = None):
    """Read a plain CSV: a time column in seconds and one column per named channel.

    Rows are resampled (linear interpolation) onto frames ``i / fps`` from the first time;
    `fps` defaults to ``1 / median(step)`` rounded to a standard rate when within 1 %.
    ARKit names are respelled canonically; other names are kept as written.

    Raises
    ------
    InputError
        no time column, no channel columns, non-numeric/NaN cells, or times that do not
        increase: each names the line and column.
    """
    path = Path(path)
    rows = _csv_rows(path, "CSV")
    if len(rows) < 3:
        raise InputError(f"{path}: a header and at least two rows are needed")
    header = [h.strip() for h in rows[0]]
    if time_column not in header:
        # the columns help with a misspelt name, but only a file that names a known channel is
        # evidently a capture: another file's first line (a link to it) is never quoted
        cols = (f"columns: {', '.join(header)}" if any(canonical_name(h) for h in header)
                else f"{len(header)} column(s), none a known channel")
        raise InputError(f"{path}: line 1: no time column {time_column!r} ({cols})")
    tcol = header.index(time_column)
    ccols = [i for i in range(len(header)) if i != tcol and header[i]]
    if not ccols:
        raise InputError(f"{path}: line 1: no channel columns beside {time_column!r}")
    names = [canonical_name(header[i]) or header[i] for i in ccols]
    data = _float_cells(rows[1:], [tcol] + ccols, [time_column] + names, path, 2)
    t, v = data[:, 0], data[:, 1:]
    steps = np.diff(t)
    if (i := _first_not_increasing(steps)) is not None:
        raise InputError(f"{path}: line {i + 3}: time {t[i + 1]:g} is not after line {i + 2}'s "
                         f"{t[i]:g} (times must increase)")
    if fps is None:
        est = 1.0 / float(np.median(steps))
        near = [r for r in STANDARD_RATES if abs(r - est) / r < 0.01]
        fps = float(near[0]) if near else est
    grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * fps + 1e-3)) + 1) / fps
    out = np.column_stack([np.interp(grid, t, v[:, j]) for j in range(v.shape[1])])
    gaps = int(np.sum(steps * fps >= 1.5))
    meta = {"source": str(path), "format": "csv", "start_s": float(t[0]), "resampled": True,
            "gaps": gaps}
    return float(fps), names, out.astype(np.float32), meta


def read_usd_weights(path, *, animation: str | None = None):
    """Blendshape weights (and head rotation, when a ``head`` joint is animated) from a USD SkelAnimation.

    Parameters
    ----------
    path : str or Path
    animation : str or None
        prim path of the SkelAnimation; default: the first one on the stage.

    Returns
    -------
    fps, channels, values, meta : as the other readers; head yaw/pitch/roll (degrees)
        follow the blendshapes when the animation has a joint whose name ends in ``head``.
    """
    from pxr import Usd, UsdSkel

    from .headpose import quat_to_yaw_pitch_roll

    path = Path(path)
    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise InputError(f"{path}: cannot open USD stage")
    prims = [p for p in stage.Traverse() if p.IsA(UsdSkel.Animation)]
    if animation is not None:
        prims = [p for p in prims if str(p.GetPath()) == animation]
    if not prims:
        raise InputError(f"{path}: no SkelAnimation" + (f" at {animation}" if animation else ""))
    anim = UsdSkel.Animation(prims[0])
    names = [canonical_name(n) or n for n in (anim.GetBlendShapesAttr().Get() or [])]
    attr = anim.GetBlendShapeWeightsAttr()
    times = attr.GetTimeSamples()
    if not names or not times:
        raise InputError(f"{path}: SkelAnimation {prims[0].GetPath()} has no time-sampled blendShapeWeights")
    fps = float(stage.GetTimeCodesPerSecond())
    steps = np.diff(times)
    if len(steps) and np.any(np.abs(steps - 1) > 1e-6):
        raise InputError(f"{path}: blendShapeWeights are not sampled on every time code "
                         f"(steps {sorted(set(np.round(steps, 3)))[:5]})")
    vals = np.array([np.array(attr.Get(t), dtype=np.float64) for t in times])
    if vals.shape[1] != len(names):
        raise InputError(f"{path}: {vals.shape[1]} weights per sample for {len(names)} blendShapes")
    joints = list(anim.GetJointsAttr().Get() or [])
    head = next((i for i, j in enumerate(joints) if str(j).split("/")[-1].lower() == "head"), None)
    channels = list(names)
    if head is not None and anim.GetRotationsAttr().GetTimeSamples():
        rot = anim.GetRotationsAttr()
        q = np.array([[r.GetReal(), *r.GetImaginary()] for r in (rot.Get(t)[head] for t in times)])
        vals = np.concatenate([vals, quat_to_yaw_pitch_roll(q)], axis=1)
        channels += HEAD_CHANNELS
    meta = {"source": str(path), "format": "usd", "animation": str(prims[0].GetPath()),
            "start_time_code": float(times[0])}
    return fps, channels, vals.astype(np.float32), meta


def read_capture(path, *, fmt: str = "auto", **kw):
    """Read any supported capture; `fmt` is ``livelinkface``, ``csv``, ``usd`` or ``auto``.

    ``auto`` picks USD for .usd/.usda/.usdc/.usdz, Live Link Face for a CSV whose header
    has a Timecode column, plain CSV otherwise.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such capture file")
    if fmt == "auto":
        if path.suffix.lower() in (".usd", ".usda", ".usdc", ".usdz"):
            fmt = "usd"
        else:
            with open(path, encoding="utf-8-sig", errors="replace") as f:
                first = f.readline().lower()
            fmt = "livelinkface" if "timecode" in first.split(",")[0] else "csv"
    readers = {"livelinkface": read_livelink_csv, "csv": read_weights_csv, "usd": read_usd_weights}
    if fmt not in readers:
        raise InputError(f"{path}: unknown capture format {fmt!r}; known: {sorted(readers)}")
    return readers[fmt](path, **kw)


def write_livelink_csv(path, channels, values: np.ndarray, fps: float, *, start: str = "00:00:00:00") -> None:
    """Write a Live Link Face style CSV (the reader's format): ARKit shapes in the app's
    capitalised spelling, head and eye angles in radians, ``HH:MM:SS:FF.mmm`` timecodes.

    Channels absent from `channels` are written as 0.
    """
    h, m, s, f, _ = parse_timecode(start)
    base = ((h * 60 + m) * 60 + s) * fps + f
    cols = ARKIT_52 + HEAD_CHANNELS + EYE_CHANNELS
    idx = {c: i for i, c in enumerate(channels)}
    n_w = len(ARKIT_52)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["Timecode", "BlendshapeCount"] + [c[0].upper() + c[1:] for c in cols])
        for i, row in enumerate(values):
            fr = base + i
            tot_s, ff = divmod(int(fr), int(round(fps)))
            hh, rem = divmod(tot_s, 3600)
            mm, ss = divmod(rem, 60)
            cells = []
            for j, c in enumerate(cols):
                v = float(row[idx[c]]) if c in idx else 0.0
                cells.append(f"{np.radians(v) if j >= n_w else v:.10f}")
            w.writerow([f"{hh % 24:02d}:{mm:02d}:{ss:02d}:{ff:02d}.000", 61] + cells)
