"""Procedural demo assets: a humanoid skeleton, dances at known tempi and their music.

Every dance is a loop of key poses, one per beat, reached *on* the beat with an easing
that has zero velocity at both ends, so the dancer momentarily stops at each beat (the
accent the motion-beat detector looks for) and moves fastest between beats. Key-pose times
are jittered by a few milliseconds (seeded) and a slow sway runs on top, so the detector
is tested on something less trivial than exact minima. The stance foot (the lower one) is
locked to the floor, so the source dances do not slide and foot sliding measured at a
transition is caused by the transition.

The music for each dance is a drum pattern at the dance's tempo (kick on every beat, accent
on the downbeat, snare on 2 and 4, hi-hat on the off-beats), so beat tracking has a known
answer. Everything is deterministic for a given seed.
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from kagura.runner.errors import InputError
from kagura.nodes.core import quat
from .skeleton import forward_kinematics

__all__ = ["humanoid_skeleton", "STYLES", "DanceStyle", "demo_dance", "demo_library", "drum_track", "FEET"]

#: name, parent, offset (cm; Y up, the character faces +Z, its left is +X)
_JOINTS = [
    ("Hips", None, (0.0, 95.0, 0.0)),
    ("Spine", "Hips", (0.0, 10.0, 0.0)),
    ("Chest", "Spine", (0.0, 15.0, 0.0)),
    ("Neck", "Chest", (0.0, 20.0, 0.0)),
    ("Head", "Neck", (0.0, 10.0, 0.0)),
    ("LeftShoulder", "Chest", (6.0, 17.0, 0.0)),
    ("LeftArm", "LeftShoulder", (12.0, 0.0, 0.0)),
    ("LeftForeArm", "LeftArm", (27.0, 0.0, 0.0)),
    ("LeftHand", "LeftForeArm", (25.0, 0.0, 0.0)),
    ("RightShoulder", "Chest", (-6.0, 17.0, 0.0)),
    ("RightArm", "RightShoulder", (-12.0, 0.0, 0.0)),
    ("RightForeArm", "RightArm", (-27.0, 0.0, 0.0)),
    ("RightHand", "RightForeArm", (-25.0, 0.0, 0.0)),
    ("LeftUpLeg", "Hips", (9.0, -5.0, 0.0)),
    ("LeftLeg", "LeftUpLeg", (0.0, -43.0, 0.0)),
    ("LeftFoot", "LeftLeg", (0.0, -42.0, 0.0)),
    ("LeftToe", "LeftFoot", (0.0, -5.0, 12.0)),
    ("RightUpLeg", "Hips", (-9.0, -5.0, 0.0)),
    ("RightLeg", "RightUpLeg", (0.0, -43.0, 0.0)),
    ("RightFoot", "RightLeg", (0.0, -42.0, 0.0)),
    ("RightToe", "RightFoot", (0.0, -5.0, 12.0)),
]
#: the ankle joints, used for floor contact and foot sliding
FEET = ("LeftFoot", "RightFoot")
_ANKLE_HEIGHT = 5.0


def humanoid_skeleton() -> dict:
    """The demo skeleton: 21 joints, T-pose rest, centimetres, Y up, facing +Z.

    Returns
    -------
    skeleton : dict
        ``joint_names`` (list of str), ``parents`` [shape=(21,)], ``offsets``
        [shape=(21, 3)], ``end_sites`` ({leaf joint: offset}).
    """
    names = [n for n, _, _ in _JOINTS]
    parents = np.array([-1 if p is None else names.index(p) for _, p, _ in _JOINTS], dtype=np.int64)
    offsets = np.array([o for _, _, o in _JOINTS], dtype=float)
    ends = {"Head": [0.0, 12.0, 0.0], "LeftHand": [10.0, 0.0, 0.0], "RightHand": [-10.0, 0.0, 0.0],
            "LeftToe": [0.0, 0.0, 5.0], "RightToe": [0.0, 0.0, 5.0]}
    return {"joint_names": names, "parents": parents, "offsets": offsets, "end_sites": ends}


# Poses are {joint: (rx, ry, rz)} in degrees, applied as R = Rz Ry Rx. Sign conventions of
# this rig: hip flexion -rx, knee flexion +rx, spine/head forward +rx, left arm down -rz,
# right arm down +rz, left arm forward -ry, right arm forward +ry, elbows forward -ry/+ry.
def _arms(l_down, r_down, l_fwd=0.0, r_fwd=0.0, l_elbow=0.0, r_elbow=0.0):
    return {"LeftArm": (0.0, -l_fwd, -l_down), "RightArm": (0.0, r_fwd, r_down),
            "LeftForeArm": (0.0, -l_elbow, 0.0), "RightForeArm": (0.0, r_elbow, 0.0)}


def _legs(l_hip=0.0, l_knee=0.0, r_hip=0.0, r_knee=0.0, l_abd=0.0, r_abd=0.0):
    return {"LeftUpLeg": (-l_hip, 0.0, l_abd), "LeftLeg": (l_knee, 0.0, 0.0),
            "LeftFoot": (-0.5 * (l_knee - l_hip), 0.0, 0.0),
            "RightUpLeg": (-r_hip, 0.0, -r_abd), "RightLeg": (r_knee, 0.0, 0.0),
            "RightFoot": (-0.5 * (r_knee - r_hip), 0.0, 0.0)}


def _bounce(k, rng):
    down = k % 2 == 0
    side = 1 if (k // 2) % 2 == 0 else -1
    return {**_legs(25 if down else 5, 50 if down else 8, 25 if down else 5, 50 if down else 8),
            **_arms(70, 70, 40 if side > 0 else 0, 0 if side > 0 else 40, 60 if side > 0 else 10, 10 if side > 0 else 60),
            "Spine": (12.0 if down else 2.0, 0.0, 0.0), "Head": (10.0 if down else -5.0, 0.0, 0.0)}


def _march(k, rng):
    left = k % 2 == 0
    return {**_legs(55 if left else 0, 80 if left else 3, 0 if left else 55, 3 if left else 80),
            **_arms(75, 75, -30 if left else 45, 45 if left else -30, 50, 50),
            "Chest": (0.0, 10.0 if left else -10.0, 0.0)}


def _wave(k, rng):
    p = k % 4
    up = [(160, 80), (110, 20), (80, 110), (20, 160)][p]
    return {**_arms(70 - up[0], 70 - up[1], 0, 0, 40 if p % 2 else 0, 0 if p % 2 else 40),
            **_legs(10, 20, 10, 20),
            "Spine": (0.0, 15.0 if p < 2 else -15.0, 8.0 if p % 2 else -8.0), "Head": (0.0, -20.0 if p < 2 else 20.0, 0.0),
            "Hips": (0.0, 20.0 if p < 2 else -20.0, 0.0)}


def _clap(k, rng):
    closed = k % 2 == 0
    return {**_arms(40 if closed else 55, 40 if closed else 55, 80 if closed else 5, 80 if closed else 5,
                    30 if closed else 80, 30 if closed else 80),
            **_legs(15 if closed else 5, 30 if closed else 10, 15 if closed else 5, 30 if closed else 10),
            "Head": (25.0 if closed else -10.0, 0.0, 0.0), "Chest": (10.0 if closed else -5.0, 0.0, 0.0)}


def _step_touch(k, rng):
    left = (k // 2) % 2 == 0
    out = k % 2 == 0
    a = 25.0 if out else 4.0
    return {**_legs(8, 15, 8, 15, a if left else 4.0, 4.0 if left else a),
            **_arms(60, 60, 60 if out else 10, 60 if out else 10, 90 if out else 20, 90 if out else 20),
            "Hips": (0.0, 0.0, -6.0 if left and out else (6.0 if out else 0.0)),
            "Head": (0.0, 25.0 if left else -25.0, 0.0)}


_ROBOT_POSES = [
    {**_arms(0, 90, 0, 0, 90, 0), "Head": (0.0, 45.0, 0.0)},
    {**_arms(90, 0, 0, 0, 0, 90), "Head": (0.0, -45.0, 0.0)},
    {**_arms(-60, -60, 0, 0, 90, 90), "Head": (-15.0, 0.0, 0.0), **_legs(20, 40, 20, 40)},
    {**_arms(80, 80, 90, 90, 0, 0), "Chest": (0.0, 30.0, 0.0)},
    {**_arms(80, 80, 90, 90, 0, 0), "Chest": (0.0, -30.0, 0.0)},
    {**_arms(45, 45, 0, 0, 120, 120), **_legs(45, 80, 0, 5), "Hips": (0.0, 30.0, 0.0)},
]


def _robot(k, rng):
    return _ROBOT_POSES[[0, 1, 2, 3, 4, 5, 3, 2][k % 8]]


#: style name -> (key pose function of beat index, easing sharpness, sway degrees, tempo)
STYLES = {
    "bounce": (_bounce, 2.0, 3.0, 96.0),
    "march": (_march, 2.5, 2.0, 104.0),
    "wave": (_wave, 2.0, 4.0, 112.0),
    "clap": (_clap, 3.0, 2.0, 120.0),
    "step_touch": (_step_touch, 2.0, 3.0, 128.0),
    "robot": (_robot, 5.0, 1.0, 140.0),
}

#: the style names as a type, so a node parameter listing styles is checked when a graph loads
DanceStyle = Literal["bounce", "march", "wave", "clap", "step_touch", "robot"]


def _choreography(style: str, k: int, rng) -> dict:
    """Key pose of beat ``k``: 8-beat phrases, the style's own move alternating with moves
    borrowed from the next two styles (dances share steps, as real ones do, so good
    transition points exist and the transition function has something to find)."""
    order = list(STYLES)
    i = order.index(style)
    phrase = [i, (i + 1) % len(order), i, (i + 2) % len(order)][(k // 8) % 4]
    return STYLES[order[phrase]][0](k % 8, rng)


def _ease(u, a):
    """Regularised incomplete beta I_u(a, a): 0 -> 1, zero slope at both ends for a > 1."""
    from scipy.special import betainc

    return betainc(a, a, np.clip(u, 0.0, 1.0))


def _pose_array(pose, names):
    e = np.zeros((len(names), 3))
    for j, n in enumerate(names):
        if n in pose:
            e[j] = pose[n]
    return e


def demo_dance(style: str, bpm: float | None = None, n_beats: int = 33, fps: float = 60.0,
               seed: int = 0, lead_in_s: float = 0.5, jitter_s: float = 0.008) -> dict:
    """One procedural dance.

    Parameters
    ----------
    style : str
        One of :data:`STYLES`.
    bpm : float or None
        Tempo (the style's own when None).
    n_beats : int
        Key poses. The choreography repeats every 32 beats (four 8-beat phrases: own move,
        the next style's, own, the one after), so 33 beats end on the first pose and the
        clip loops seamlessly from its last beat to its first. The clip lasts ``lead_in_s + n_beats / bpm * 60 + 0.5`` seconds.
    fps : float
    seed : int
        Jitter and sway phase.
    lead_in_s : float
        Time of the first beat.
    jitter_s : float
        Standard deviation of the key-pose timing (humanisation).

    Returns
    -------
    fields : dict
        ``MotionClip`` fields (``name = style``); ``meta["music"]`` holds the ground truth:
        ``bpm``, ``beat_times``, ``downbeat_times`` (4/4) and ``key_times`` (when each key
        pose is actually reached, the jittered beats).

    Raises
    ------
    InputError
        If `style` is not one of :data:`STYLES`.
    """
    if style not in STYLES:
        raise InputError(f"unknown dance style {style!r}; styles: {', '.join(STYLES)}")
    fn, sharp, sway, default_bpm = STYLES[style]
    bpm = float(bpm or default_bpm)
    rng = np.random.default_rng([seed, list(STYLES).index(style)])
    sk = humanoid_skeleton()
    names = sk["joint_names"]
    period = 60.0 / bpm
    beats = lead_in_s + period * np.arange(n_beats)
    keys = beats + np.clip(rng.normal(0.0, jitter_s, n_beats), -3 * jitter_s, 3 * jitter_s)
    keys[0] = beats[0]
    T = int(np.floor((beats[-1] + 0.5) * fps)) + 1
    t = np.arange(T) / fps
    key_eul = np.stack([_pose_array(_choreography(style, k, rng), names) for k in range(n_beats)])  # (K, J, 3)
    # segment k runs from key k to key k+1; before the first key and after the last: hold
    k = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, n_beats - 1)
    k1 = np.minimum(k + 1, n_beats - 1)
    span = np.where(k1 > k, keys[k1] - keys[k], 1.0)
    u = np.where(k1 > k, (t - keys[k]) / span, 0.0)
    s = _ease(u, sharp)[:, None, None]
    eul = (1 - s) * key_eul[k] + s * key_eul[k1]
    # Sway on the spine with a two-beat period; its speed is zero on the beats (cos).
    phase = rng.uniform(0, 2 * np.pi)
    sway_deg = sway * np.cos(np.pi * (t - lead_in_s) / period) * np.cos(phase)
    eul[:, names.index("Spine"), 2] += sway_deg
    rot = quat.from_euler(eul[..., ::-1], "ZYX", degrees=True)  # (T, J, 4), eul stored as (rx, ry, rz)
    root = _plant_feet(sk, rot)
    music = {"bpm": bpm, "beat_times": beats.tolist(), "downbeat_times": beats[::4].tolist(),
             "key_times": keys.tolist()}
    return {"name": style, "joint_names": names, "parents": sk["parents"], "offsets": sk["offsets"],
            "root_translation": root, "rotations": rot, "fps": float(fps),
            "meta": {"end_sites": sk["end_sites"], "music": music, "generator": f"kagura demo {style} seed {seed}"}}


def _plant_feet(sk, rot):
    """Root translation that keeps the stance (lower) ankle fixed on the floor."""
    names = sk["joint_names"]
    feet = [names.index(f) for f in FEET]
    T = len(rot)
    _, pos = forward_kinematics(sk["parents"], sk["offsets"], np.zeros((T, 3)), rot)
    ankle = pos[:, feet]  # (T, 2, 3) relative to the root
    root = np.zeros((T, 3))
    root[:, 1] = _ANKLE_HEIGHT - ankle[:, :, 1].min(axis=1)
    stance = int(np.argmin(ankle[0, :, 1]))
    for t in range(1, T):
        lower = int(np.argmin(ankle[t, :, 1]))
        # hysteresis: change feet only when the other one is clearly lower
        if lower != stance and ankle[t, stance, 1] - ankle[t, lower, 1] > 0.5:
            stance = lower
        root[t, [0, 2]] = root[t - 1, [0, 2]] + ankle[t - 1, stance, [0, 2]] - ankle[t, stance, [0, 2]]
    return root


def demo_library(n_beats: int = 33, fps: float = 60.0, seed: int = 0, styles=None) -> list[dict]:
    """All demo dances (:data:`STYLES`, at their own tempi), as ``MotionClip`` field dicts."""
    return [demo_dance(s, n_beats=n_beats, fps=fps, seed=seed) for s in (styles or STYLES)]


def drum_track(beat_times, duration: float, sr: int = 22050, beats_per_bar: int = 4,
               seed: int = 0) -> np.ndarray:
    """A drum pattern on a beat grid: the demo music.

    Parameters
    ----------
    beat_times : np.ndarray [shape=(B,)]
        Seconds; the first is a downbeat.
    duration : float
        Seconds of audio.
    sr : int
    beats_per_bar : int
    seed : int
        Hi-hat noise.

    Returns
    -------
    y : np.ndarray [shape=(round(duration * sr),), float32]
        Peak 0.8. Kick on every beat (louder on downbeats), snare on beats 2 and 4, closed
        hi-hat on the off-beats, a crash and a 55 Hz bass note on downbeats.
    """
    rng = np.random.default_rng(seed)
    kick_level = 0.3
    n = int(round(duration * sr))
    y = np.zeros(n)
    beat_times = np.asarray(beat_times, dtype=float)

    def add(t0, sig):
        s = int(round(t0 * sr))
        if 0 <= s < n:
            m = min(len(sig), n - s)
            y[s:s + m] += sig[:m]

    tk = np.arange(int(0.35 * sr)) / sr
    kick = np.sin(2 * np.pi * (50 * tk + 70 * 0.04 * (1 - np.exp(-tk / 0.04)))) * np.exp(-tk / 0.12)
    ts = np.arange(int(0.2 * sr)) / sr
    snare = (0.6 * rng.standard_normal(len(ts)) + 0.4 * np.sin(2 * np.pi * 330 * ts)) * np.exp(-ts / 0.05)
    th = np.arange(int(0.06 * sr)) / sr
    hat = np.diff(rng.standard_normal(len(th) + 1)) * np.exp(-th / 0.015)
    tc = np.arange(int(0.4 * sr)) / sr
    bass = np.sin(2 * np.pi * 55.0 * tc) * np.minimum(tc / 0.005, 1.0) * np.exp(-tc / 0.25)
    crash = np.diff(rng.standard_normal(len(tc) + 1)) * np.exp(-tc / 0.15)
    for b, t0 in enumerate(beat_times):
        pos = b % beats_per_bar
        # Every beat has a kick, so the beat period dominates tempo estimation; the downbeat's
        # kick is the loudest and carries a bass note and a crash, since downbeat estimators
        # look for the bar's strongest onset, in the low end (audio.song: below 200 Hz) or
        # overall. The snare (tone above 200 Hz) marks 2 and 4 lightly.
        add(t0, (1.0 if pos == 0 else kick_level) * kick)
        if pos == 0:
            add(t0, 0.5 * bass)
            add(t0, 0.35 * crash)
        if pos in (1, 3):
            add(t0, 0.2 * snare)
        if b + 1 < len(beat_times):
            add(0.5 * (t0 + beat_times[b + 1]), 0.12 * hat)
    return (0.8 * y / max(np.abs(y).max(), 1e-9)).astype(np.float32)
