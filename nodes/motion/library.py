"""A dance library: clips on one skeleton, their music, their analysis, the transition table.

A *library* is any object with the fields of kagura's ``MotionLibrary`` port type
(``clips, bpm, beat_times, downbeat_times, weight_effort, motion_beats, beat_goodness,
meta``); a *table* one with the fields of ``TransitionTable``. The builders here return
those fields as dicts, so this module stays free of the runner.

The transition table is E_pose of eq. 5.1 for every ordered pair of clips at beat
resolution (seed 5.4.2 precomputes it "for every combination as a pre-process"), stored as
one matrix over the concatenated beats of all clips; E_beat is separable and is recomputed
from the per-beat goodness at query time, so a query with new weights (the pinch fader)
costs one row.
"""
from __future__ import annotations

import numpy as np

from kagura.runner.errors import InputError
from pathlib import Path

from . import analysis, retarget
from .skeleton import (check_clip, clip_positions, floor_contact_height, foot_joints, map_to_skeleton, resample,
                       skeleton_difference, skeleton_height, travel_on_root)

#: default weight of the stance-foot term added to eq. 5.1 (:func:`analysis.e_stance`). Off: at
#: 0.25 it made the real crossfades worse (CMU stance-foot jump 27.5 -> 30.9 cm, pose-jump ratio
#: 0.70 -> 0.85; Bandai 17.5 -> 18.4 cm; docs/dance_dj.md), so the table keeps the stances and a
#: caller may weigh them, but the ranking does not by default
STANCE_WEIGHT = 0.0

__all__ = ["STANCE_WEIGHT", "song_music", "clip_music", "regular_bpm", "track_music", "build_library", "transition_table", "e_trans_block", "candidates",
           "best_transition", "timeline", "clip_index"]


def song_music(song) -> dict | None:
    """A SongInfo as the music dict the motion modules use (tempo by regression on the grid)."""
    if song is None:
        return None
    beats = np.asarray(song.beats, dtype=float)
    bpm = regular_bpm(beats) if len(beats) >= 2 else float(song.tempo_bpm)
    return {"bpm": bpm, "beat_times": beats.tolist(), "downbeat_times": np.asarray(song.downbeats, dtype=float).tolist(),
            "duration": float(song.duration), "source": str(song.source)}


def clip_music(clip) -> dict | None:
    """Music metadata of a clip (``meta["music"]``: bpm, beat_times, downbeat_times) or None."""
    m = (clip.meta or {}).get("music")
    if not m or "beat_times" not in m:
        return None
    return m


def regular_bpm(beats: np.ndarray) -> float:
    """Tempo of a beat grid: 60 / the slope of a line through (beat index, time)."""
    # Slope of a line through (index, time): robust to one late or early beat, unlike the
    # median period (which librosa's frame grid rounds: 117.45 for 120 BPM).
    k = np.arange(len(beats))
    return float(60.0 / np.polyfit(k, beats, 1)[0])


def track_music(y: np.ndarray, sr: int, name: str = "music", beats_per_bar: int = 4, min_contrast_db: float = 1.0):
    """Beat grid of a music track (:func:`kagura.nodes.audio.beats.track_beats`: the same at any
    sample rate, the competing tempo octave in ``meta["tempo"]``).

    Parameters
    ----------
    y : np.ndarray [shape=(n,)]
    sr : int
    name : str
        Named in errors.
    beats_per_bar : int
    min_contrast_db : float
        Beat salience required (see Raises).

    Returns
    -------
    song : SongInfo
        ``kagura.nodes.audio.song.SongInfo`` (its melody is estimated too and unused here).

    Raises
    ------
    InputError
        Fewer than 4 beats (silence), no beat salience (a steady tone or noise: the onset
        strength at the tracked beats is less than ``min_contrast_db`` above the median
        frame's), or beats so irregular there is no tempo (the median deviation of the beat
        periods from their median exceeds 25 %).

    Notes
    -----
    librosa places a regular grid even on a steady sine tone (its onset envelope is noise,
    normalised); the salience check is what rejects it. Measured contrasts: demo drums 16-24,
    real songs in ../shared 2.5-7, white noise 0.3, a sine tone 0.04.
    """
    from ..audio.song import song_from_audio

    y = np.asarray(y, dtype=np.float32)
    song = song_from_audio(y, sr, beats_per_bar=beats_per_bar, name=name)
    contrast = song.meta["beat_contrast_db"]
    if contrast < min_contrast_db:
        raise InputError(f"{name}: no detectable beat: onsets at the {len(song.beats)} tracked beats are only "
                         f"{contrast:.2f} dB above a typical frame (at least {min_contrast_db} needed); "
                         f"give the beat times as metadata instead")
    p = np.diff(song.beats)
    spread = float(np.median(np.abs(p - np.median(p))) / np.median(p))
    if spread > 0.25:
        raise InputError(f"{name}: no steady beat detected (beat periods vary by {100 * spread:.0f} % around "
                         f"their median); give the beat times as metadata instead")
    return song


def build_library(clips, music=None, fps: float | None = None, joint_map: dict | None = None,
                  smooth_s: float = 0.0, name: str = "library", min_confidence: float = 0.6,
                  free_cue_s: float = 0.5, profile=None, feet=None) -> dict:
    """Put clips on one skeleton and frame rate and analyse them (seed 5.4.1).

    Parameters
    ----------
    clips : list of MotionClip-like
        The first clip's skeleton is the library's.
    music : list of (dict or None) or None
        Per clip ``{"beat_times": [...], "bpm": float, "downbeat_times": [...]}`` (from beat
        tracking its audio); None entries fall back to the clip's ``meta["music"]`` and then
        to a tempo estimated from the motion (:func:`analysis.beats_from_motion`).
    fps : float or None
        Common frame rate (the first clip's when None); other clips are resampled.
    joint_map : dict or None
        ``{clip joint: library joint}`` applied to clips whose skeleton differs (renaming only:
        rest orientations must agree). Without it, a clip on another skeleton is retargeted
        (:func:`retarget.retarget`, bone directions, leg-length scale, the library's floor)
        when skeleton profiles fit both, else refused listing the differing joints.
    profile : dict, str or None
        The library skeleton's profile (:mod:`retarget`; None: detected from the joint names).
    feet : list of str or None
        Foot joints (default: the profile's, else names ending in "foot"), kept in
        ``meta["feet"]`` for the mixer's foot lock and the evaluation.
    smooth_s : float
        Weight Effort smoothing (seconds); 0.03-0.05 helps on noisy mocap.
    name : str
    min_confidence : float
        A clip's motion beats count when :func:`analysis.motion_periodicity` is at least this
        confident of them. Below it the clip falls back: with music, its motion beats are the
        music's beats (E_beat neutral, ``g = 1``); without, it plays free.
    free_cue_s : float
        A free clip's cue points (every this many seconds): rows of the transition table and
        CUE targets, not a tempo (a free deck is never time-stretched by SYNC).

    Returns
    -------
    fields : dict
        ``MotionLibrary`` fields. ``beat_goodness[c][k]`` is the E_beat curve ``g`` of clip
        ``c`` at its music beat ``k``. ``meta`` says per clip where its beats came from
        (``beat_source``: the music's source, "metadata", "motion" or "free"), how sure the
        motion's own beats are (``beat_confidence``, ``beat_confidence_reason``), what was
        used where they are not (``beat_fallback``: None, "music" or "free") and how many
        seconds of music beyond the motion's end were cut off (``music_trimmed_s``).

    Notes
    -----
    A clip's music must not outlast its motion (the decks would hold a frozen last pose):
    music beats after the clip's last frame are dropped, and a clip left with fewer than 2
    beats of its music is refused.

    Raises
    ------
    InputError
        No clips, a bad clip, clips on different skeletons without a map (listing the
        differing joints), or two clips with the same name.
    """
    clips = list(clips)
    if not clips:
        raise InputError(f"{name}: a library needs at least one clip")
    names = [c.name for c in clips]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{name}: clip names must be unique; repeated: {dup}")
    music = list(music) if music is not None else [None] * len(clips)
    if len(music) != len(clips):
        raise InputError(f"{name}: {len(clips)} clips but {len(music)} music entries")
    for c in clips:
        check_clip(c)
    ref = clips[0]
    fps = float(fps or ref.fps)
    out_clips, bpm, beat_times, downbeats, wes, mbs, goods, sources = [], [], [], [], [], [], [], []
    confs, reasons, fallbacks, trimmed = [], [], [], []
    if isinstance(profile, (str, Path)):
        profile = retarget.spelled_for(retarget.load_profile(profile), ref.joint_names)
    ref_profile = profile or retarget.detect_profile(ref.joint_names)
    if feet is None:
        feet = ref_profile["feet"] if ref_profile else [ref.joint_names[j] for j in foot_joints(ref.joint_names)]
    foot_joints(ref.joint_names, list(feet))   # names that are not in the skeleton are an error now
    retargeted = []
    for c, m in zip(clips, music):
        if c is not ref and not joint_map and skeleton_difference(c, ref) and ref_profile is not None \
                and retarget.detect_profile(c.joint_names) is not None:
            c = retarget.retarget(c, ref, target_profile=ref_profile)
            retargeted.append(c.name)
        c = c if c is ref else map_to_skeleton(c, ref, joint_map if joint_map else None)
        c = travel_on_root(resample(c, fps))
        # one pass over the rotations per clip: the smoothed curve and the periodicity checks
        # are all smoothings of the raw Weight Effort
        we_raw = analysis.weight_effort(c.rotations, fps)
        we = analysis.smooth_weight_effort(we_raw, fps, smooth_s)
        given = m is not None
        m = m or clip_music(c)
        duration = (len(c.rotations) - 1) / fps
        fallback, cut = None, 0.0
        if m is not None:
            beats = np.asarray(m["beat_times"], dtype=float)
            end = max(float(m.get("duration") or 0.0), float(beats[-1]) if len(beats) else 0.0)
            cut = max(end - duration, 0.0)
            beats = beats[beats <= duration + 1e-9]
            if len(beats) < 2:
                raise InputError(f"{name}: clip {c.name!r}: its music has {len(beats)} beats within the motion's "
                                 f"{duration:.2f} s; at least 2 are needed")
            tempo = float(m.get("bpm") or regular_bpm(beats))
            db = np.asarray(m.get("downbeat_times", beats[::4]), dtype=float)
            db = db[db <= duration + 1e-9]
            sources.append(str(m.get("source") or "audio") if given else "metadata")
            own = analysis.motion_periodicity(c.rotations, fps, smooth_s, period_s=float(np.median(np.diff(beats))),
                                              we_raw=we_raw)
            if own["confidence"] < min_confidence:
                fallback = "music"
        else:
            own = analysis.motion_periodicity(c.rotations, fps, smooth_s, we_raw=we_raw)
            if own["confidence"] >= min_confidence:
                tempo, beats = analysis.beats_from_motion(we, fps)
                tempo = float(tempo)
                sources.append("motion")
            else:
                # no guessed tempo: cue points only, and SYNC leaves the deck at its own speed
                fallback = "free"
                beats = np.arange(0.0, duration + 1e-9, free_cue_s)
                if len(beats) < 2:
                    raise InputError(f"{name}: clip {c.name!r} ({duration:.2f} s) is shorter than two cue points")
                tempo = 60.0 / free_cue_s
                sources.append("free")
            db = beats[::4]
        period = np.diff(beats)
        # per-frame beat period, for music whose tempo drifts
        t = np.arange(len(we)) / fps
        per = np.interp(t, 0.5 * (beats[1:] + beats[:-1]), period) if len(period) > 1 else np.full(len(t), period[0])
        if fallback is None:
            mb = analysis.motion_beats(we, fps, per)
            g = analysis.beat_curve(beats, mb / fps, beats)
        else:
            # the motion's own beats are not to be trusted: its beats are the music's (or none
            # at all), and E_beat does not favour or penalise any of its cue points
            mb = np.round(beats * fps).astype(np.int64) if fallback == "music" else np.zeros(0, np.int64)
            g = np.ones(len(beats))
        confs.append(round(float(own["confidence"]), 4))
        reasons.append(own["reason"])
        fallbacks.append(fallback)
        trimmed.append(round(cut, 4))
        out_clips.append(c)
        bpm.append(tempo)
        beat_times.append(beats)
        downbeats.append(db)
        wes.append(we)
        mbs.append(mb)
        goods.append(g)
    return {"name": name, "clips": out_clips, "bpm": bpm, "beat_times": beat_times,
            "downbeat_times": downbeats, "weight_effort": wes, "motion_beats": mbs,
            "beat_goodness": goods,
            "meta": {"fps": fps, "height": skeleton_height(ref), "smooth_s": smooth_s,
                     "beat_source": sources, "beat_confidence": confs, "beat_confidence_reason": reasons,
                     "beat_fallback": fallbacks, "min_confidence": min_confidence, "music_trimmed_s": trimmed,
                     "profile": ref_profile["name"] if ref_profile else None, "feet": list(feet),
                     "retargeted": retargeted,
                     "sigma_beats": 0.1}}


def clip_index(library, clip) -> int:
    """Index of a clip given by index or name, with a clear error."""
    names = [c.name for c in library.clips]
    if isinstance(clip, (int, np.integer)):
        if not 0 <= clip < len(names):
            raise InputError(f"clip index {clip} is out of range (the library has {len(names)} clips)")
        return int(clip)
    if clip not in names:
        raise InputError(f"no clip named {clip!r} in the library; clips: {', '.join(names)}")
    return names.index(clip)


def transition_table(library, window_s: float = 1.0 / 3.0, samples: int = 5, percentile: float = 95.0,
                     joint_weights=None, on_progress=None) -> dict:
    """E_pose (seed 5.4.2) between every pair of beats of every pair of clips.

    Parameters
    ----------
    library : MotionLibrary-like
    window_s : float
        Kovar window length (a third of a second, as in Motion Graphs).
    samples : int
        Frames sampled in the window.
    percentile : float
        Of all distances, the one that maps to E_pose = 1 (:func:`analysis.e_pose_scale`).
    joint_weights : np.ndarray [shape=(J,)] or None
    on_progress : callable(int) or None
        Called with the number of clips whose point clouds are done.

    Returns
    -------
    fields : dict
        ``TransitionTable`` fields: ``clip_names``, ``offsets`` [shape=(C + 1,)] (clip ``c``'s
        beats are rows ``offsets[c]:offsets[c + 1]``), ``pose_distance`` [shape=(N, N),
        float32] (aligned RMS distance, skeleton units), ``pose_scale``, ``beat_goodness``
        [shape=(N,)], ``beat_times`` [shape=(N,)], ``meta``.
    """
    fps = library.meta["fps"]
    window = max(int(round(window_s * fps)), 1)
    xz, y, offsets, stance = [], [], [0], []
    wsum = None
    feet = foot_joints(library.clips[0].joint_names, library.meta.get("feet"))[:2]
    contact = floor_contact_height(library.clips, feet)
    for c, (clip, beats) in enumerate(zip(library.clips, library.beat_times)):
        starts = np.round(np.asarray(beats) * fps).astype(int)
        # the clip streams through: posed only at the frames its windows sample (a few per
        # beat), and only its point clouds are kept
        frames = analysis.window_frames(starts, window, samples, len(clip.rotations))
        pos = clip_positions(clip, frames.ravel()).reshape(frames.shape + (-1, 3))   # (N, S, J, 3)
        # the window's first frame is the beat's (clamped to the clip as before)
        stance.append(analysis.stance_feet(pos[:, 0][:, feet, 1], contact))
        a, b, wsum = analysis.window_clouds(pos, joint_weights)
        del pos
        xz.append(a)
        y.append(b)
        offsets.append(offsets[-1] + len(starts))
        if on_progress:
            on_progress(c + 1)
    XZ = np.concatenate(xz)
    Y = np.concatenate(y)
    dist = analysis.pose_distance(XZ, Y, XZ, Y, wsum)
    return {"clip_names": [c.name for c in library.clips], "offsets": np.asarray(offsets, dtype=np.int64),
            "pose_distance": dist, "pose_scale": analysis.e_pose_scale(dist, percentile),
            "beat_goodness": np.concatenate([np.asarray(g, dtype=float) for g in library.beat_goodness]),
            "beat_times": np.concatenate([np.asarray(b, dtype=float) for b in library.beat_times]),
            "meta": {"window_s": window_s, "samples": samples, "percentile": percentile,
                     "stance_weight": STANCE_WEIGHT, "contact_height": contact},
            "stance": np.concatenate(stance)}


def _block(table, a: int, b: int):
    o = table.offsets
    return slice(int(o[a]), int(o[a + 1])), slice(int(o[b]), int(o[b + 1]))


def _stance_cost(table, rows, cols, w3: float) -> np.ndarray | float:
    """w3 * E_stance between table rows and columns (0 for tables without stances)."""
    st = getattr(table, "stance", None)
    if st is None or w3 == 0:
        return 0.0
    return w3 * analysis.e_stance(np.atleast_1d(st[rows]), np.atleast_1d(st[cols]))


def e_trans_block(table, a: int, b: int, w1: float = 0.5, w2: float = 0.5, rows=None,
                  w3: float = STANCE_WEIGHT) -> np.ndarray:
    """E_trans (eq. 5.1) from the beats of clip ``a`` to the beats of clip ``b``.

    Parameters
    ----------
    table : TransitionTable-like
    a, b : int
        Clip indices.
    w1, w2 : float
        Weights of E_beat and E_pose.
    rows : slice, int array or None
        Beats of ``a`` to evaluate (all when None).
    w3 : float
        Weight of the stance-foot term (:func:`analysis.e_stance`), added to eq. 5.1.

    Returns
    -------
    e : np.ndarray [shape=(Na', Nb)]
    """
    ra, rb = _block(table, a, b)
    idx = np.arange(ra.start, ra.stop)
    if rows is not None:
        idx = idx[rows]
    ga = table.beat_goodness[idx]
    gb = table.beat_goodness[rb]
    e_pose = np.minimum(table.pose_distance[idx, rb] / table.pose_scale, 1.0)
    return analysis.e_trans(analysis.e_beat(np.atleast_1d(ga), gb), np.atleast_2d(e_pose), w1, w2) \
        + _stance_cost(table, idx, rb, w3)


def candidates(table, a: int, i: int, b: int, k: int = 5, w1: float = 0.5, w2: float = 0.5,
               min_tail_beats: int = 4, w3: float = STANCE_WEIGHT) -> list[dict]:
    """Best transition targets from beat ``i`` of clip ``a`` into clip ``b`` (the CUE query).

    Parameters
    ----------
    table : TransitionTable-like
    a, i : int
        Source clip and its music beat (deck A's current or next beat).
    b : int
        Target clip.
    k : int
        How many candidates.
    w1, w2 : float
        Eq. 5.1 weights.
    min_tail_beats : int
        Targets need this many beats of ``b`` after them (a transition into the last beat
        would run out of dance at once).

    Returns
    -------
    ranked : list of dict
        Best first: ``{"beat": j, "time": seconds in b, "e_trans", "e_beat", "e_pose"}``.
    """
    na = int(table.offsets[a + 1] - table.offsets[a])
    nb = int(table.offsets[b + 1] - table.offsets[b])
    if not 0 <= i < na:
        raise InputError(f"beat {i} is outside clip {table.clip_names[a]!r} (it has {na} beats)")
    ra, rb = _block(table, a, b)
    row = ra.start + i
    gb = table.beat_goodness[rb]
    e_b = 1.0 - table.beat_goodness[row] * gb
    e_p = np.minimum(table.pose_distance[row, rb] / table.pose_scale, 1.0)
    cost = w1 * e_b + w2 * e_p + np.ravel(_stance_cost(table, row, rb, w3))
    exclude = np.arange(nb) > nb - 1 - min_tail_beats if nb > min_tail_beats else None
    if a == b:
        # jumping to the beat one is on is no transition
        ex = np.zeros(nb, bool) if exclude is None else exclude.copy()
        ex[i] = True
        exclude = ex
    idx, c = analysis.rank_candidates(cost, k, exclude)
    bt = table.beat_times[rb]
    return [{"beat": int(j), "time": float(bt[j]), "e_trans": float(cj), "e_beat": float(e_b[j]),
             "e_pose": float(e_p[j])} for j, cj in zip(idx, c)]


def best_transition(table, a: int, i: int, b: int, wait_beats: int = 0, w1: float = 0.5, w2: float = 0.5,
                    min_tail_beats: int = 4, fade_beats: int = 1, w3: float = STANCE_WEIGHT) -> dict:
    """The best transition from clip ``a`` into clip ``b`` when deck A may play on for up to
    ``wait_beats`` beats from beat ``i`` first (a DJ waits for a better moment, to the bar).

    Parameters
    ----------
    table : TransitionTable-like
    a, i, b : int
        Source clip, the beat it is at (or next reaches), target clip.
    wait_beats : int
        Source beats ``i .. i + wait_beats`` are considered (0: :func:`candidates`' best).
    w1, w2, w3 : float
        Eq. 5.1 weights and the stance term's (:func:`e_trans_block`).
    min_tail_beats : int
        Targets need this many beats of ``b`` after them.
    fade_beats : int
        Source beats need this many beats of ``a`` after them, and one more (the fade plays
        deck A on).

    Returns
    -------
    best : dict
        ``{"source_beat": i', "wait_beats": i' - i, "beat": j, "e_trans"}``: the lowest E_trans
        over the source beats in the wait and every allowed target (on ties the earliest).
    """
    na = int(table.offsets[a + 1] - table.offsets[a])
    nb = int(table.offsets[b + 1] - table.offsets[b])
    if not 0 <= i < na:
        raise InputError(f"beat {i} is outside clip {table.clip_names[a]!r} (it has {na} beats)")
    if wait_beats < 0:
        raise InputError(f"wait_beats must be 0 or more, got {wait_beats}")
    rows = np.arange(i, max(min(i + int(wait_beats), na - 1 - fade_beats - 1), i) + 1)
    e = e_trans_block(table, a, b, w1, w2, rows=rows, w3=w3)
    e[:, max(nb - min_tail_beats, 1):] = np.inf
    if a == b:
        # jumping to the beat one is on is no transition
        e[rows[:, None] == np.arange(nb)[None, :]] = np.inf
    u, j = np.unravel_index(int(np.argmin(e)), e.shape)
    return {"source_beat": int(rows[u]), "wait_beats": int(rows[u] - i), "beat": int(j), "e_trans": float(e[u, j])}


def timeline(table, a: int, b: int, w1: float = 0.5, w2: float = 0.5) -> np.ndarray:
    """Per beat of clip ``a``, the best E_trans reachable in clip ``b`` (the deck timeline
    colour of seed section 5.5: red large, blue small).

    Returns
    -------
    best : np.ndarray [shape=(Na,)]
    """
    return e_trans_block(table, a, b, w1, w2).min(axis=1)
