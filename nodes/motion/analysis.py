"""The DanceDJ transition function (seed section 5.4, eq. 5.1).

``E_trans(i, j) = w1 E_beat(i, j) + w2 E_pose(i, j)`` scores a transition from music beat
``i`` of dance A to music beat ``j`` of dance B; lower is better. The pieces:

- **Weight Effort** ``WE(f)``: the sum over joints of angular speed (seed fig. 5.3; Laban's
  Weight Effort as used by Shiratori, Nakazawa & Ikeuchi 2006).
- **Motion beats**: frames where WE is the minimum of a window one music beat period wide
  (the dancer "hits" a pose and momentarily stops).
- **E_beat** (seed 5.4.1, fig. 5.4): the motion beats, put on the music's beat axis and
  smoothed with a Gaussian of sigma 0.1 beat, give a curve ``g`` in [0, 1] that is a row
  of equal bumps when motion and music agree. ``E_beat(i, j) = 1 - g_A(i) g_B(j)``: zero
  when both music beats carry a motion beat. (NOTES.md section 3 fixes sigma and the range;
  the product of the two sides is kagura's reading, recorded in docs/dance_dj.md.)
- **E_pose** (seed 5.4.2, Kovar, Gleicher & Pighin 2002): the RMS distance between the
  point clouds of joint positions over a short window starting at each beat, after the
  rigid motion about the vertical axis and the floor translation that aligns them best
  (closed form). Normalised by a library-wide scale so w1 and w2 act on comparable units.

Everything here is plain numpy on arrays: no clip classes, no runner.
"""
from __future__ import annotations

import numpy as np

from kagura.runner.errors import InputError
from kagura.nodes.core import quat

__all__ = [
    "frame_rotation_angles",
    "smooth_weight_effort",
    "weight_effort",
    "motion_beats",
    "beats_from_motion",
    "beat_interval_deviation",
    "motion_periodicity",
    "time_to_beat",
    "beat_curve",
    "e_beat",
    "window_frames",
    "window_clouds",
    "pose_windows",
    "pose_distance",
    "floor_alignment",
    "e_pose_scale",
    "e_trans",
    "stance_feet",
    "e_stance",
    "rank_candidates",
]


#: frames per block of :func:`frame_rotation_angles`: its temporaries stay in cache and its
#: memory stays bounded whatever the clip's length
_ANGLE_BLOCK = 256


def frame_rotation_angles(rotations: np.ndarray) -> np.ndarray:
    """Angle of each joint's rotation from one frame to the next, summed over joints.

    Parameters
    ----------
    rotations : np.ndarray [shape=(T, J, 4)]
        Parent-local unit quaternions.

    Returns
    -------
    angles : np.ndarray [shape=(T - 1,)]
        Radians: ``sum_j angle(conj(q[t, j]) q[t + 1, j])``, equal to
        :func:`quat.angle_between` summed over joints to about 1e-15 rad per joint.

    Notes
    -----
    For unit quaternions ``a`` and ``b`` on the same hemisphere (``b`` negated when
    ``a . b < 0``), the rotation from ``a`` to ``b`` turns by ``4 asin(|a - b| / 2)``: the
    chord subtends half the rotation angle on the 3-sphere. The difference ``a - b`` is
    taken directly, so small angles keep their precision (``arccos(a . b)`` would lose it),
    and no product quaternion is formed: one pass over component planes per block of
    frames instead of the Hamilton product's sixteen strided multiplications.
    """
    r = np.asarray(rotations, dtype=float)
    T = len(r)
    out = np.empty(max(T - 1, 0))
    for s in range(0, T - 1, _ANGLE_BLOCK):
        e = min(s + _ANGLE_BLOCK, T - 1)
        q = np.moveaxis(r[s:e + 1], -1, 0).copy()              # (4, n + 1, J) component planes
        a, b = q[:, :-1], q[:, 1:]
        side = np.copysign(1.0, a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
        d = a - b * side
        chord = np.sqrt(np.einsum("ktj,ktj->tj", d, d))
        out[s:e] = np.arcsin(np.minimum(0.5 * chord, 1.0)).sum(axis=1)
    return 4.0 * out


def smooth_weight_effort(we: np.ndarray, fps: float, smooth_s: float) -> np.ndarray:
    """The Gaussian smoothing of :func:`weight_effort` applied to an unsmoothed curve.

    Parameters
    ----------
    we : np.ndarray [shape=(T,)]
        :func:`weight_effort` with ``smooth_s=0``.
    fps : float
    smooth_s : float
        Standard deviation in seconds (0: ``we`` unchanged).

    Returns
    -------
    we_smoothed : np.ndarray [shape=(T,)]
        Equal to ``weight_effort(rotations, fps, smooth_s)``: one Weight Effort serves both
        the library's curve and :func:`motion_periodicity`'s raw and smoothed checks.
    """
    if smooth_s <= 0:
        return we
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(we, smooth_s * fps, mode="nearest")


def weight_effort(rotations: np.ndarray, fps: float, smooth_s: float = 0.0) -> np.ndarray:
    """Weight Effort: the sum over joints of angular speed, per frame (seed fig. 5.3).

    Parameters
    ----------
    rotations : np.ndarray [shape=(T, J, 4)]
        Parent-local unit quaternions.
    fps : float
    smooth_s : float
        Standard deviation in seconds of an optional Gaussian smoothing (0: none). Mocap
        jitter adds spurious minima; procedural clips need none.

    Returns
    -------
    we : np.ndarray [shape=(T,)]
        Radians per second, summed over joints. Central differences inside the clip,
        one-sided at its ends.
    """
    T = len(rotations)
    if T < 2:
        raise InputError(f"Weight Effort needs at least 2 frames, got {T}")
    step = frame_rotation_angles(rotations) * fps  # (T-1,)
    we = np.empty(T)
    we[0], we[-1] = step[0], step[-1]
    # Central difference: the mean of the two one-frame speeds around a frame.
    we[1:-1] = 0.5 * (step[:-1] + step[1:])
    return smooth_weight_effort(we, fps, smooth_s)


def motion_beats(we: np.ndarray, fps: float, beat_period_s) -> np.ndarray:
    """Motion beats: frames where Weight Effort is lowest within one music beat period.

    Parameters
    ----------
    we : np.ndarray [shape=(T,)]
    fps : float
    beat_period_s : float or np.ndarray [shape=(T,)]
        The music's beat period (Shiratori et al. 2006 size the window by it); an array
        gives a per-frame period for music with a changing tempo.

    Returns
    -------
    frames : np.ndarray [shape=(M,), int64]
        Sorted frame indices. A frame qualifies when it is the minimum of WE over the window
        ``[f - P/2, f + P/2]`` (``P`` the period in frames) and that window lies inside the
        clip, so at most one beat falls in any period and the clip's first and last half beat,
        where the window is cut off, report none. A flat minimum reports its middle frame.
    """
    we = np.asarray(we, dtype=float)
    T = len(we)
    half = np.broadcast_to(np.maximum(np.round(np.asarray(beat_period_s, dtype=float) * fps / 2), 1), (T,)).astype(int)
    from scipy.ndimage import minimum_filter1d

    # one running minimum per distinct window width (a changing tempo has a few): the
    # frames inside the clip see the same window as a per-frame slice would
    lo = np.empty(T)
    for h in np.unique(half):
        at = half == h
        lo[at] = minimum_filter1d(we, 2 * int(h) + 1, mode="nearest")[at]
    f = np.arange(T)
    inside = (f - half >= 0) & (f + half < T)
    k = np.flatnonzero((we <= lo + 1e-12) & inside)
    if len(k) == 0:
        return np.zeros(0, dtype=np.int64)
    # collapse runs of consecutive equal minima to their middle frame
    first = np.r_[0, np.flatnonzero(np.diff(k) != 1) + 1]
    length = np.diff(np.r_[first, len(k)])
    return k[first + length // 2].astype(np.int64)


def beats_from_motion(we: np.ndarray, fps: float, bpm_range=(60.0, 180.0)) -> tuple[float, np.ndarray]:
    """A beat grid from the motion alone, for dances that come without music or metadata.

    Parameters
    ----------
    we : np.ndarray [shape=(T,)]
    fps : float
    bpm_range : (float, float)
        Tempi considered.

    Returns
    -------
    bpm : float
        The tempo at the highest peak of WE's autocorrelation within ``bpm_range``.
    beat_times : np.ndarray [shape=(B,)]
        A constant grid at that tempo, its phase placed where WE is lowest on average.

    Notes
    -----
    Not in the seed (its dances all had music). A constant grid is a stand-in: E_beat then
    measures how regular the motion beats are.
    """
    we = np.asarray(we, dtype=float)
    x = we - we.mean()
    if len(x) < 4 or not np.any(x):
        raise InputError("cannot estimate a tempo from a motion without movement")
    lo = int(np.ceil(60.0 / bpm_range[1] * fps))
    hi = min(int(np.floor(60.0 / bpm_range[0] * fps)), len(x) - 1)
    if hi <= lo:
        raise InputError(f"the clip ({len(we) / fps:.2f} s) is too short to estimate a tempo")
    # the autocorrelation at the lags of the tempo range only (a full correlation is
    # quadratic in the clip's length: 0.1 s for a 3-minute clip, for a few dozen lags)
    lags = np.arange(lo, hi + 1)
    r = np.array([np.dot(x[:len(x) - k], x[k:]) for k in lags]) / (len(x) - lags)
    # the highest *peak*: a smooth signal's autocorrelation falls with lag, so the plain
    # maximum would sit at the fastest tempo allowed
    peaks = np.flatnonzero((r[1:-1] > r[:-2]) & (r[1:-1] >= r[2:])) + 1
    if len(peaks) == 0:
        raise InputError(f"no periodic movement between {bpm_range[0]:g} and {bpm_range[1]:g} BPM in the "
                         f"motion; give the clip's beat times as metadata")
    k = int(peaks[np.argmax(r[peaks])])
    # parabolic interpolation of the peak: an integer lag alone rounds the tempo to the frame
    # grid (33 frames at 60 fps is 109.1 BPM, not 110) and the grid drifts over a long clip
    frac = 0.0
    if 0 < k < len(r) - 1:
        den = r[k - 1] - 2 * r[k] + r[k + 1]
        frac = 0.5 * (r[k - 1] - r[k + 1]) / den if den < 0 else 0.0
    period = (lo + k + frac) / fps
    t = np.arange(len(we)) / fps
    phases = np.arange(0.0, period, 1.0 / fps)
    # mean WE on the grid of each phase, all phases at once (grids shorter by one beat where
    # the last beat would fall after the clip's end)
    count = np.floor((t[-1] - phases) / period).astype(int) + 1
    grid = phases[:, None] + period * np.arange(count.max())[None, :]
    valid = np.arange(count.max())[None, :] < count[:, None]
    on_grid = np.interp(np.where(valid, grid, 0.0), t, we)
    cost = np.where(count > 0, np.where(valid, on_grid, 0.0).sum(axis=1) / np.maximum(count, 1), np.inf)
    phase = float(phases[int(np.argmin(cost))])
    times = phase + period * np.arange(int(np.floor((t[-1] - phase) / period)) + 1)
    return 60.0 / period, times


def beat_interval_deviation(motion_beat_frames: np.ndarray, fps: float, period_s: float) -> float:
    """How far motion beats are from a steady pulse: the median of ``|interval - P| / P``.

    Parameters
    ----------
    motion_beat_frames : np.ndarray [shape=(M,)]
        From :func:`motion_beats`.
    fps : float
    period_s : float
        The beat period ``P`` the motion beats were found with.

    Returns
    -------
    dev : float
        0 for motion beats on every period; 1 when fewer than 3 motion beats give no interval
        to judge (no evidence of a pulse counts as none).
    """
    d = np.diff(np.asarray(motion_beat_frames, dtype=float)) / fps
    if len(d) < 2:
        return 1.0
    return float(np.median(np.abs(d - period_s)) / period_s)


def motion_periodicity(rotations: np.ndarray, fps: float, smooth_s: float = 0.0, period_s: float | None = None,
                       check_smooth_s: float = 0.04, max_tempo_change: float = 0.02,
                       bpm_range=(60.0, 180.0), we_raw: np.ndarray | None = None) -> dict:
    """Confidence that a motion has a steady beat of its own, and its tempo.

    Parameters
    ----------
    rotations : np.ndarray [shape=(T, J, 4)]
    fps : float
    smooth_s : float
        The library's Weight Effort smoothing; the motion is judged both raw and smoothed
        (by ``check_smooth_s`` when ``smooth_s`` is 0), since mocap jitter and the smoothing
        that removes it can each make or move a pulse.
    period_s : float or None
        The paired music's beat period (its median): the motion beats are judged against it.
        None: against the motion's own tempo (:func:`beats_from_motion`) of each version.
    check_smooth_s : float
    max_tempo_change : float
        Own tempi of the raw and smoothed motion further apart than this (relative) are an
        octave or phase flip: confidence 0.
    bpm_range : (float, float)
    we_raw : np.ndarray [shape=(T,)] or None
        ``weight_effort(rotations, fps)`` when the caller has it (computed here otherwise):
        both versions are smoothings of it.

    Returns
    -------
    result : dict
        ``confidence`` in [0, 1]: ``1 - 2 max(dev_raw, dev_smoothed)`` clipped (dev from
        :func:`beat_interval_deviation`), 0 on a tempo flip or no periodic movement;
        ``bpm`` (the smoothed motion's own tempo, None without music when there is none),
        ``bpm_raw``, ``bpm_smoothed``, ``dev_raw``, ``dev_smoothed``, ``reason`` (what the
        confidence rests on, in words for a message).

    Notes
    -----
    Not in the seed (its dances all had music and steady beats). Measured on the real clips
    in ../shared (docs/dance_dj.md): CMU modern dances 0-0.2 (005_09's own tempo is 109 BPM
    raw and 63 smoothed), Bandai walks 0.86-0.94, the Bandai kick 0 (no periodic movement),
    the demo dances against their music 0.9-1.0; the library's threshold is 0.6.
    """
    s = smooth_s if smooth_s > 0 else check_smooth_s
    out = {"bpm": None, "reason": ""}
    devs = []
    raw = weight_effort(rotations, fps) if we_raw is None else np.asarray(we_raw, dtype=float)
    for key, sm in (("raw", 0.0), ("smoothed", s)):
        we = smooth_weight_effort(raw, fps, sm)
        if period_s is None:
            try:
                bpm, _ = beats_from_motion(we, fps, bpm_range)
            except InputError as e:
                out.update({f"bpm_{key}": None, f"dev_{key}": 1.0, "confidence": 0.0, "reason": str(e)})
                return out
            p = 60.0 / bpm
        else:
            bpm, p = None, float(period_s)
        bpm = None if bpm is None else float(bpm)
        out[f"bpm_{key}"] = bpm
        out[f"dev_{key}"] = beat_interval_deviation(motion_beats(we, fps, p), fps, p)
        devs.append(out[f"dev_{key}"])
    conf = float(np.clip(1.0 - 2.0 * max(devs), 0.0, 1.0))
    if period_s is None:
        a, b = out["bpm_raw"], out["bpm_smoothed"]
        out["bpm"] = out["bpm_smoothed"] if smooth_s > 0 else a
        if abs(a - b) > max_tempo_change * min(a, b):
            conf = 0.0
            out["reason"] = (f"its tempo is {a:.1f} BPM raw and {b:.1f} BPM smoothed ({s:g} s): "
                             f"no steady beat of its own")
    if not out["reason"]:
        out["reason"] = f"its motion-beat intervals are {100 * max(devs):.0f} % off the period (median)"
    out["confidence"] = conf
    return out


def time_to_beat(t: np.ndarray, beat_times: np.ndarray) -> np.ndarray:
    """Position on the music's beat axis (beat 0 at ``beat_times[0]``), fractional.

    Parameters
    ----------
    t : np.ndarray [shape=(N,)]
        Seconds.
    beat_times : np.ndarray [shape=(B,)], B >= 2, increasing.

    Returns
    -------
    x : np.ndarray [shape=(N,)]
        Linear between beats, extrapolated with the first and last beat period outside.
    """
    b = np.asarray(beat_times, dtype=float)
    t = np.asarray(t, dtype=float)
    if len(b) < 2:
        raise InputError(f"a beat grid needs at least 2 beats, got {len(b)}")
    x = np.interp(t, b, np.arange(len(b), dtype=float))
    x = np.where(t < b[0], (t - b[0]) / (b[1] - b[0]), x)
    return np.where(t > b[-1], len(b) - 1 + (t - b[-1]) / (b[-1] - b[-2]), x)


def beat_curve(t: np.ndarray, motion_beat_times: np.ndarray, beat_times: np.ndarray,
               sigma_beats: float = 0.1) -> np.ndarray:
    """How close each time is to a motion beat, in music beats, as a Gaussian (seed fig. 5.4).

    Parameters
    ----------
    t : np.ndarray [shape=(N,)]
        Seconds at which to evaluate (music beat times for E_beat, frames for the figure).
    motion_beat_times : np.ndarray [shape=(M,)]
    beat_times : np.ndarray [shape=(B,)]
        The music beat grid that defines the beat axis.
    sigma_beats : float
        Gaussian width in beats (the seed's 0.1).

    Returns
    -------
    g : np.ndarray [shape=(N,)]
        In [0, 1]: ``exp(-d^2 / (2 sigma^2))`` with ``d`` the distance in beats to the
        nearest motion beat. When every music beat carries a motion beat, ``g`` sampled on the
        music beats is all ones and ``g`` over time is a train of equal bumps.
    """
    x = time_to_beat(t, beat_times)
    m = np.sort(time_to_beat(np.asarray(motion_beat_times, dtype=float), beat_times))
    if len(m) == 0:
        return np.zeros_like(x)
    k = np.clip(np.searchsorted(m, x), 1, len(m)) if len(m) > 1 else np.ones_like(x, dtype=int)
    d = np.abs(x - m[k - 1])
    if len(m) > 1:
        d = np.minimum(d, np.abs(x - m[np.minimum(k, len(m) - 1)]))
    return np.exp(-0.5 * (d / sigma_beats) ** 2)


def e_beat(g_a: np.ndarray, g_b: np.ndarray) -> np.ndarray:
    """E_beat(i, j) = 1 - g_A(i) g_B(j): the beat term of eq. 5.1, in [0, 1].

    Parameters
    ----------
    g_a : np.ndarray [shape=(Na,)]
        :func:`beat_curve` of dance A at its music beats.
    g_b : np.ndarray [shape=(Nb,)]

    Returns
    -------
    e : np.ndarray [shape=(Na, Nb)]
    """
    return 1.0 - np.outer(g_a, g_b)


def window_frames(starts: np.ndarray, window: int, samples: int, n_frames: int) -> np.ndarray:
    """The frames :func:`pose_windows` samples: ``samples`` frames evenly over each window.

    Parameters
    ----------
    starts : np.ndarray [shape=(N,)]
        First frame of each window.
    window : int
        Window length in frames.
    samples : int
    n_frames : int
        Frames in the clip: frames past its end are clamped to its last frame.

    Returns
    -------
    frames : np.ndarray [shape=(N, samples), int]
    """
    offs = np.round(np.linspace(0, max(window - 1, 0), samples)).astype(int)
    return np.clip(np.asarray(starts)[:, None] + offs[None, :], 0, n_frames - 1)


def window_clouds(cloud_positions: np.ndarray, joint_weights: np.ndarray | None = None):
    """Kovar point clouds from the joint positions at each window's sampled frames.

    Parameters
    ----------
    cloud_positions : np.ndarray [shape=(N, S, J, 3)]
        World joint positions (Y up) at the frames of :func:`window_frames`.
    joint_weights : np.ndarray [shape=(J,)] or None
        Per-joint weights (uniform when None).

    Returns
    -------
    xz, y, total_weight
        As :func:`pose_windows`.
    """
    cloud_positions = np.asarray(cloud_positions, dtype=float)
    N, S, J, _ = cloud_positions.shape
    w = np.ones(J) if joint_weights is None else np.asarray(joint_weights, dtype=float)
    sw = np.sqrt(np.tile(w, S) / 1.0)  # (P,)
    cloud = cloud_positions.reshape(N, S * J, 3)
    wt = sw ** 2
    c = cloud[..., 0] + 1j * cloud[..., 2]
    c = c - (c * wt).sum(axis=1, keepdims=True) / wt.sum()
    return c * sw, cloud[..., 1] * sw, float(wt.sum())


def pose_windows(positions: np.ndarray, starts: np.ndarray, window: int, samples: int = 5,
                 joint_weights: np.ndarray | None = None):
    """Kovar point clouds: joint positions over a window after each start frame.

    Parameters
    ----------
    positions : np.ndarray [shape=(T, J, 3)]
        World joint positions (Y up).
    starts : np.ndarray [shape=(N,)]
        First frame of each window (frames past the end are clamped to the last frame).
    window : int
        Window length in frames (Kovar uses about a third of a second).
    samples : int
        Frames sampled evenly within the window (the cost grows linearly with it).
    joint_weights : np.ndarray [shape=(J,)] or None
        Per-joint weights (uniform when None).

    Returns
    -------
    xz : np.ndarray [shape=(N, P), complex]
        Horizontal coordinates ``x + i z``, centred per cloud and multiplied by the square
        root of the weights (P = samples * J).
    y : np.ndarray [shape=(N, P)]
        Heights times the square roots of the weights.
    total_weight : float
        Sum of the weights of one cloud.

    Notes
    -----
    A DJ crossfade plays both dances forward from the transition, so both windows start at
    the transition beat (Kovar's windows straddle it: A's ends and B's starts there). A
    caller that has only the positions at :func:`window_frames` (the transition table: a
    few frames per beat, not the whole clip) uses :func:`window_clouds` on them.
    """
    positions = np.asarray(positions, dtype=float)
    return window_clouds(positions[window_frames(starts, window, samples, len(positions))], joint_weights)


def pose_distance(xz_a, y_a, xz_b, y_b, total_weight: float, block: int | None = None,
                  return_yaw: bool = False, dtype=np.complex64):
    """E_pose before normalisation: aligned RMS distance between every pair of clouds.

    Parameters
    ----------
    xz_a, y_a : np.ndarray [shape=(Na, P)]
        From :func:`pose_windows`.
    xz_b, y_b : np.ndarray [shape=(Nb, P)]
        When these are the very arrays ``xz_a, y_a`` (a library against itself), only one
        triangle of the symmetric result is computed and the other mirrored: half the work.
    total_weight : float
    block : int or None
        Rows per matrix product (None: about a million entries per block), bounding the
        temporaries to ``block * Nb`` numbers.
    return_yaw : bool
        Also return the yaw (radians, about +Y) that best aligns cloud ``j`` of B onto cloud
        ``i`` of A.
    dtype : numpy complex dtype
        complex64 halves time and memory: distances agree with complex128's to about
        ``1e-6`` of the clouds' size (``|a|^2 / total_weight``) in the squared distance.

    Returns
    -------
    d : np.ndarray [shape=(Na, Nb), float32]
        ``sqrt(min_{theta, x0, z0} sum_p w_p |a_p - T(b_p)|^2 / sum_p w_p)`` in the units of
        the positions, ``T`` a rotation by ``theta`` about the vertical plus a floor
        translation ``(x0, z0)``.
    yaw : np.ndarray [shape=(Na, Nb)], only with ``return_yaw``.

    Notes
    -----
    Kovar, Gleicher & Pighin 2002, section 3.1, in complex form: with the horizontal parts
    centred, the best rotation is ``-arg(sum conj(a) b)`` and the residual is
    ``|a|^2 + |b|^2 - 2 |sum conj(a) b|`` plus the height term, so one matrix product gives
    all pairs. The height term ``|y_a - y_b|^2`` is the same after subtracting any height
    per point from both sides; the mean over both sets is subtracted first, so the
    cancellation in ``|y_a|^2 + |y_b|^2 - 2 y_a . y_b`` acts on the heights' spread (about a
    tenth of a dancer's height), not on the heights themselves.
    """
    symmetric = xz_b is xz_a and y_b is y_a and not return_yaw
    y_mean = (y_a.sum(axis=0) + (0.0 if symmetric else y_b.sum(axis=0))) / (len(y_a) + (0 if symmetric else len(y_b)))
    y_a = y_a - y_mean
    y_b = y_a if symmetric else y_b - y_mean
    na = (np.abs(xz_a) ** 2).sum(axis=1) + (y_a ** 2).sum(axis=1)
    nb = na if symmetric else (np.abs(xz_b) ** 2).sum(axis=1) + (y_b ** 2).sum(axis=1)
    B = np.ascontiguousarray(xz_b.T.astype(dtype))
    YB = np.ascontiguousarray(y_b.T.astype(np.float32 if dtype == np.complex64 else float))
    Na, Nb = len(xz_a), len(xz_b)
    block = int(block or max(64, (1 << 20) // max(Nb, 1)))
    out = np.empty((Na, Nb), dtype=np.float32)
    yaw = np.empty_like(out) if return_yaw else None
    for s in range(0, Na, block):
        e = min(s + block, Na)
        c0 = s if symmetric else 0   # the symmetric case: columns from the diagonal on
        A = np.conj(xz_a[s:e]).astype(dtype)
        C = A @ B[:, c0:]
        cost = na[s:e, None] + nb[None, c0:] - 2.0 * np.abs(C) - 2.0 * (y_a[s:e].astype(YB.dtype) @ YB[:, c0:])
        out[s:e, c0:] = np.sqrt(np.maximum(cost, 0.0) / total_weight)
        if return_yaw:
            # A rotation by phi about +Y maps x + iz to (x + iz) e^{-i phi}; the best
            # complex factor is e^{-i arg C}, so phi = arg C.
            yaw[s:e] = np.angle(C)
        if symmetric:
            out[e:, s:e] = out[s:e, e:].T
            diag = out[s:e, s:e]
            lower = np.tril_indices(e - s, -1)
            diag[lower] = diag.T[lower]
    return (out, yaw) if return_yaw else out


def floor_alignment(target: np.ndarray, moving: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """The rotation about the vertical and the floor translation that best put one pose on another.

    Parameters
    ----------
    target, moving : np.ndarray [shape=(J, 3)]
        World joint positions (Y up) of two poses of one skeleton.

    Returns
    -------
    yaw : float
        Radians about +Y.
    c_moving, c_target : np.ndarray [shape=(3,)]
        Floor centroids (y = 0): ``R(yaw) (p - c_moving) + c_target`` maps ``moving`` onto
        ``target`` with the least squared distance.

    Notes
    -----
    Kovar, Gleicher & Pighin 2002 (section 3.1), the closed form of :func:`pose_distance` for
    one frame: the crossfader places a deck with the alignment E_pose scored, not by its root
    alone (a root's heading says little about where a dancer's arms and legs are).
    """
    a = np.asarray(target, dtype=float)
    b = np.asarray(moving, dtype=float)
    ca = a.mean(axis=0) * [1.0, 0.0, 1.0]
    cb = b.mean(axis=0) * [1.0, 0.0, 1.0]
    za = (a[:, 0] - ca[0]) + 1j * (a[:, 2] - ca[2])
    zb = (b[:, 0] - cb[0]) + 1j * (b[:, 2] - cb[2])
    return float(np.angle(np.sum(np.conj(za) * zb))), cb, ca


def e_pose_scale(distances: np.ndarray, percentile: float = 95.0) -> float:
    """The library-wide distance that maps to E_pose = 1.

    Parameters
    ----------
    distances : np.ndarray
        Aligned RMS distances of all pairs of the library (any shape).
    percentile : float

    Returns
    -------
    scale : float
        The given percentile, so E_pose spans [0, 1] for nearly every pair and the weights
        w1, w2 of eq. 5.1 trade comparable quantities.
    """
    d = np.asarray(distances)
    if d.dtype != np.float32:
        d = d.astype(float).ravel()
        d = d[np.isfinite(d)]
        s = float(np.percentile(d, percentile)) if len(d) else 0.0
        return s if s > 0 else 1.0
    n, at = _float32_order_statistics(d, lambda n: _percentile_ranks(n, percentile))
    if n == 0:
        return 1.0
    a, b = at
    # np.percentile's linear rule between the two order statistics around the rank
    t = (n - 1) * (float(percentile) / 100.0) - _percentile_ranks(n, percentile)[0]
    s = b - (b - a) * (1.0 - t) if t >= 0.5 else a + (b - a) * t
    return s if s > 0 else 1.0


def _percentile_ranks(n: int, percentile: float) -> list[int]:
    """The 0-based ranks np.percentile's linear rule interpolates between, of ``n`` values."""
    lo = int(np.floor((n - 1) * (float(percentile) / 100.0)))
    return [lo, min(lo + 1, n - 1)]


def _float32_order_statistics(values: np.ndarray, ranks_of, chunk: int = 1 << 20) -> tuple[int, list]:
    """Exact order statistics of the finite values of a large float32 array, in bounded memory.

    Parameters
    ----------
    values : np.ndarray [float32, any shape]
    ranks_of : callable(int) -> list of int
        The 0-based ranks wanted, given the number of finite values.
    chunk : int
        Values handled at once (the only temporaries).

    Returns
    -------
    n : int
        Finite values.
    at : list of float
        The values at those ranks (empty when ``n`` is 0).

    Notes
    -----
    A radix selection on the top 16 bits of each float (sign, exponent, 7 bits of mantissa):
    one pass counts them, one pass collects the few values in the buckets that hold the
    ranks, which are sorted. Buckets of positive floats rise with their bits, negative ones
    fall, and an all-ones exponent holds only infinities and NaNs. np.partition would copy
    the whole array (128 MB for a 16-clip table) and np.percentile first converts it to
    float64 (256 MB).
    """
    flat = values.reshape(-1)
    hist = np.zeros(1 << 16, dtype=np.int64)
    for s in range(0, len(flat), chunk):
        hist += np.bincount(flat[s:s + chunk].view(np.uint32) >> 16, minlength=1 << 16)
    # buckets in the order of their values, finite ones only
    order = np.r_[np.arange(0xFF7F, 0x7FFF, -1), np.arange(0, 0x7F80)]
    counts = hist[order]
    n = int(counts.sum())
    if n == 0:
        return 0, []
    ranks = [int(r) for r in ranks_of(n)]
    cum = np.cumsum(counts)
    at = [int(np.searchsorted(cum, r, side="right")) for r in ranks]   # positions in `order`
    keep = sorted(set(at))
    found = {k: [] for k in keep}
    for s in range(0, len(flat), chunk):
        part = flat[s:s + chunk]
        top = part.view(np.uint32) >> 16
        for k in keep:
            found[k].append(part[top == order[k]])
    found = {k: np.sort(np.concatenate(v)) for k, v in found.items()}
    return n, [float(found[k][r - int(cum[k] - counts[k])]) for r, k in zip(ranks, at)]


def e_trans(e_beat_ij: np.ndarray, e_pose_ij: np.ndarray, w1: float = 0.5, w2: float = 0.5) -> np.ndarray:
    """Eq. 5.1: ``E_trans = w1 E_beat + w2 E_pose`` (weights in [0, 1], the pinch fader).

    Parameters
    ----------
    e_beat_ij, e_pose_ij : np.ndarray [shape=(Na, Nb)]
    w1, w2 : float

    Returns
    -------
    e : np.ndarray [shape=(Na, Nb)]
    """
    if not (0.0 <= w1 <= 1.0 and 0.0 <= w2 <= 1.0):
        raise InputError(f"transition weights must lie in [0, 1], got w1={w1}, w2={w2}")
    return w1 * e_beat_ij + w2 * e_pose_ij


def stance_feet(foot_heights: np.ndarray, contact_height: float) -> np.ndarray:
    """Which foot a pose stands on.

    Parameters
    ----------
    foot_heights : np.ndarray [shape=(N, 2)]
        Heights of the two feet (left, right in the order given) at N poses.
    contact_height : float
        A foot lower than this is on the floor (:func:`skeleton.floor_contact_height`).

    Returns
    -------
    stance : np.ndarray [shape=(N,), int8]
        0 or 1 when exactly that foot is on the floor; -1 when both or neither are.
    """
    h = np.asarray(foot_heights, dtype=float)
    low = h < contact_height
    return np.where(low[:, 0] & ~low[:, 1], 0, np.where(low[:, 1] & ~low[:, 0], 1, -1)).astype(np.int8)


def e_stance(s_a: np.ndarray, s_b: np.ndarray) -> np.ndarray:
    """Stance-foot term of the transition cost: 1 when A stands on one foot and B on the other.

    Not in the seed. The mixer's foot lock holds deck A's stance foot through a crossfade; a
    target standing on the other foot has that foot in the air, so the held foot and the
    incoming pose disagree (the issue measured ranked cues no better than random on it).
    Measured on the real clips, weighing this term in made the stance-foot jump worse, not
    better (docs/dance_dj.md), so the library's default weight is 0.

    Parameters
    ----------
    s_a : np.ndarray [shape=(Na,)]
    s_b : np.ndarray [shape=(Nb,)]
        From :func:`stance_feet`.

    Returns
    -------
    e : np.ndarray [shape=(Na, Nb)]
        0 where either pose has no single stance foot.
    """
    a = np.asarray(s_a)[:, None]
    b = np.asarray(s_b)[None, :]
    return ((a >= 0) & (b >= 0) & (a != b)).astype(float)


def rank_candidates(cost_row: np.ndarray, k: int = 5, exclude: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` lowest-cost targets of one row of E_trans, best first.

    Parameters
    ----------
    cost_row : np.ndarray [shape=(Nb,)]
    k : int
    exclude : np.ndarray [shape=(Nb,), bool] or None
        Targets not allowed (for example beats too close to the end of B).

    Returns
    -------
    index : np.ndarray [shape=(k',), int64]
    cost : np.ndarray [shape=(k',)]
        ``k' = min(k, allowed targets)``.
    """
    c = np.asarray(cost_row, dtype=float)
    if exclude is not None:
        c = np.where(exclude, np.inf, c)
    n = int(np.isfinite(c).sum())
    k = min(k, n)
    if k <= 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    idx = np.argpartition(c, k - 1)[:k] if k < len(c) else np.arange(len(c))
    idx = idx[np.argsort(c[idx], kind="stable")]
    return idx.astype(np.int64), c[idx]
