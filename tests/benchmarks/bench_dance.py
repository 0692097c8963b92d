"""DanceDJ benchmark: library analysis and transition table at the seed's scale, candidate
queries, and one mixer frame.

The seed's library: 16 dances of about 3 minutes; here 60 fps and 100 joints (the CMU rig
of ../shared). Clips are synthetic (smooth random joint motion with accents on a beat grid
at 96-140 BPM) unless --bvh gives a real dance, which is then looped to the length asked.

    .venv/bin/python tests/benchmarks/bench_dance.py                  # full size
    .venv/bin/python tests/benchmarks/bench_dance.py --clips 4 --minutes 0.5 --json out/bench_dance.json

Baselines, measured in the same run: the transition table against a per-pair loop of the
same closed form (Kovar's alignment one pair of beats at a time, timed on a sample of pairs
and scaled), the analysis and tables together against one read of their input (the floor:
``analysis_input_pass_floor_s``), the mixer frame's FK against a per-joint Python loop, the
mixer frame against one FK by depth levels (``skeleton.pose_positions``, issue 17's floor), and
on the real clips the paced crossfades against linear ones of the asked length.
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from kagura.nodes.core import quat
from kagura.nodes.motion import analysis  # noqa: E402
from kagura.nodes.motion.demo import humanoid_skeleton  # noqa: E402
from kagura.nodes.motion.library import build_library, candidates, transition_table  # noqa: E402
from kagura.nodes.motion.mixer import MasterClock, Mixer  # noqa: E402
from kagura.nodes.motion.skeleton import clip_positions, pose_positions  # noqa: E402
from kagura.nodes.motion.types import MotionLibrary, TransitionTable  # noqa: E402
from kagura.nodes.core.types import MotionClip  # noqa: E402


def skeleton_100():
    """The demo humanoid plus finger chains: 100 joints (as many as the CMU rig)."""
    sk = humanoid_skeleton()
    names, parents, offsets = list(sk["joint_names"]), list(sk["parents"]), [list(o) for o in sk["offsets"]]
    hands = [names.index("LeftHand"), names.index("RightHand")]
    k = 0
    while len(names) < 100:
        h = hands[k % 2]
        side = 1.0 if k % 2 == 0 else -1.0
        f = (k // 2) % 5
        prev = h
        for seg in range(3):
            if len(names) >= 100:
                break
            names.append(f"{'Left' if side > 0 else 'Right'}Finger{f}_{seg}_{k // 10}")
            parents.append(prev)
            offsets.append([side * (3.0 if seg else 4.0), 0.0, (f - 2) * 1.5 if seg == 0 else 0.0])
            prev = len(names) - 1
        k += 1
    return names, np.array(parents), np.array(offsets, dtype=float)


def synthetic_clip(name, names, parents, offsets, seconds, fps, bpm, rng):
    T = int(seconds * fps)
    J = len(names)
    t = np.arange(T) / fps
    period = 60.0 / bpm
    # joint angles reach key values on the beats (smoothstep between them): Weight Effort
    # has its minima on the beat grid, as in the demo dances
    n_beats = int(np.ceil(seconds / period)) + 2
    keys = rng.normal(0.0, 0.35, size=(n_beats, J, 3))
    u = t / period
    k = np.floor(u).astype(int)
    s = u - k
    s = (3 * s * s - 2 * s ** 3)[:, None, None]
    eul = (1 - s) * keys[k] + s * keys[k + 1]
    rot = quat.from_euler(eul, "ZYX")
    root = np.c_[20 * np.sin(0.1 * t), 95 + 3 * np.sin(2 * np.pi * t / period), 20 * np.cos(0.13 * t)]
    beats = np.arange(0.0, seconds, period)
    return MotionClip(name=name, joint_names=names, parents=parents, offsets=offsets, root_translation=root,
                      rotations=rot, fps=fps, meta={"music": {"bpm": bpm, "beat_times": beats.tolist(),
                                                              "downbeat_times": beats[::4].tolist()}})


def looped_bvh(path, name, seconds, rng):
    from kagura.nodes.motion.bvh import read_bvh

    c = MotionClip(**read_bvh(path))
    T = int(seconds * c.fps)
    start = int(rng.integers(0, len(c.rotations)))
    idx = (start + np.arange(T)) % len(c.rotations)
    return MotionClip(name=name, joint_names=c.joint_names, parents=c.parents, offsets=c.offsets,
                      root_translation=c.root_translation[idx], rotations=c.rotations[idx], fps=c.fps, meta={})


def input_pass_floor(clips) -> float:
    """Seconds for one read of the analysis's input (every clip's rotations and root, the
    benchmark's 52 M floats): the floor the analysis and tables are compared with."""
    t0 = time.perf_counter()
    for c in clips:
        np.add.reduce(c.rotations, axis=None)
        np.add.reduce(c.root_translation, axis=None)
    return time.perf_counter() - t0


def per_pair_baseline(lib, n_pairs, rng, window, samples):
    """Seconds per beat pair for Kovar's closed form evaluated one pair at a time."""
    fps = lib.meta["fps"]
    clouds = []
    for clip, beats in zip(lib.clips[:2], lib.beat_times[:2]):
        starts = np.round(np.asarray(beats) * fps).astype(int)
        xz, y, w = analysis.pose_windows(clip_positions(clip), starts, window, samples)
        clouds.append((xz, y))
    (xa, ya), (xb, yb) = clouds
    ii = rng.integers(0, len(xa), n_pairs)
    jj = rng.integers(0, len(xb), n_pairs)
    t0 = time.perf_counter()
    for i, j in zip(ii, jj):
        analysis.pose_distance(xa[i:i + 1], ya[i:i + 1], xb[j:j + 1], yb[j:j + 1], w)
    return (time.perf_counter() - t0) / n_pairs


def fk_loop(parents, offsets, root, rot):
    pos = np.empty((len(parents), 3))
    g = np.empty((len(parents), 4))
    pos[0], g[0] = root, rot[0]
    for j in range(1, len(parents)):
        p = parents[j]
        g[j] = quat.mul(g[p], rot[j])
        pos[j] = pos[p] + quat.rotate(g[p], offsets[j])
    return pos


def music_beat_figures() -> dict:
    """Issue 13's music-beat figures on the real excerpts in ../shared/data/audio (none without it):
    GuitarSet F-measure, and the largest / smallest tempo of one song at 22.05, 44.1, 48 kHz."""
    import librosa
    import mir_eval

    from kagura.nodes.audio.beats import track_beats

    audio = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "audio"
    gs = audio / "beats" / "guitarset" / "00_BN1-129-Eb_comp_mic.wav"
    song = audio / "Kevin_MacLeod_-_Vibe_Ace.ogg"
    if not (gs.is_file() and song.is_file()):
        return {}
    doc = json.loads(gs.with_name("00_BN1-129-Eb_comp.jams").read_text())
    truth = np.array([o["time"] for n in doc["annotations"] if n["namespace"] == "beat_position" for o in n["data"]])
    y, sr = librosa.load(gs, sr=None)
    f = mir_eval.beat.f_measure(truth, track_beats(y, sr)["beats"])
    y, sr = librosa.load(song, sr=None)
    tempi = [track_beats(librosa.resample(y, orig_sr=sr, target_sr=r, res_type="soxr_hq") if r != sr else y, r)["bpm"]
             for r in (22050, 44100, 48000)]
    return {"beat_f_measure_guitarset": round(float(f), 3),
            "tempo_ratio_across_sample_rates_max": round(max(tempi) / min(tempi), 6)}


SHARED_BVH = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "bvh"
REAL_LIBRARIES = {"cmu": ["cmu_005_02", "cmu_005_05", "cmu_005_09"],
                  "bandai": ["bandai/dataset-1_walk_musical_001", "bandai/dataset-1_kick_normal_001",
                             "bandai/dataset-2_walk_normal_001"]}


#: how long deck A may play on for a better cut in the "wait" figures: one bar of four beats
#: (cue points, 0.5 s each, on free-play clips), the DJ's unit (docs/dance_dj.md has the whole curve)
WAIT_BAR_BEATS = 4


def ranking_bounds(lib, trials, min_tail_beats: int = 4, wait_beats: int = 0, fade_beats: int = 1) -> dict:
    """How low the ranked pose jump can go on a library, from transition_quality's trials.

    The jump at a cut is the single-frame RMS joint distance after the mixer's floor alignment
    (Kovar's closed form on one frame), so the best target any ranking could pick is found
    without rendering: over B's allowed cues (``best_cue``), and over every frame up to the
    last allowed cue (``best_frame``: targets between cues, which the mixer cannot CUE to today),
    from the trial's beat of A or any of the ``wait_beats`` after it (the source beats
    :func:`library.best_transition` considers). Returned over the random cues' mean jump, as
    the ranked one is."""
    fps = lib.meta["fps"]
    names = [c.name for c in lib.clips]
    pos = [clip_positions(c) for c in lib.clips]
    cue, frame, rnd = [], [], []
    for t in trials:
        a, b, i = names.index(t["a"]), names.index(t["b"]), t["i"]
        beats_b = np.asarray(lib.beat_times[b])
        allowed = np.round(beats_b[:max(len(beats_b) - min_tail_beats, 1)] * fps).astype(int)
        na = len(lib.beat_times[a])
        src = np.asarray(lib.beat_times[a])[i:max(min(i + wait_beats, na - 1 - fade_beats - 1), i) + 1]
        xa, ya, w = analysis.pose_windows(pos[a], np.round(src * fps).astype(int), 1, 1)
        every = np.arange(0, allowed[-1] + 1)
        xb, yb, _ = analysis.pose_windows(pos[b], every, 1, 1)
        d = analysis.pose_distance(xa, ya, xb, yb, w, dtype=np.complex128)
        cue.append(d[:, np.minimum(allowed, d.shape[1] - 1)].min())
        frame.append(d.min())
        rnd.append(t["random"]["pose_jump"])
    return {"best_cue_over_random_pose_jump_ratio": round(float(np.mean(cue) / np.mean(rnd)), 3),
            "best_frame_over_random_pose_jump_ratio": round(float(np.mean(frame) / np.mean(rnd)), 3)}


#: the velocity term's time scales tried (seconds: each joint's cloud point also where its
#: velocity would carry it that much later), chosen by cross-validation on the first library
VELOCITY_TAUS_S = (0.0, 0.02, 0.05, 0.1, 0.2)
#: trials the velocity term's time scale is chosen on (never the benchmark's own, seed 0)
CV_SEEDS = (1, 2)


def _cut_clouds(pos, frames, tau, fps):
    """Single-frame Kovar clouds at ``frames``: the pose, and with ``tau`` > 0 also each joint
    moved on by its velocity (central differences) for ``tau`` seconds."""
    f = np.clip(frames, 0, len(pos) - 1)
    if tau > 0:
        v = (pos[np.minimum(f + 1, len(pos) - 1)] - pos[np.maximum(f - 1, 0)]) * (fps / 2.0)
        pts = np.concatenate([pos[f], pos[f] + tau * v], axis=1)
    else:
        pts = pos[f]
    return analysis.pose_windows(pts, np.arange(len(f)), 1, 1)


def ranking_at_once(lib, trials, taus=VELOCITY_TAUS_S, w1: float = 0.5, w2: float = 0.5,
                    min_tail_beats: int = 4, sigma_beats: float = 0.1) -> dict:
    """Ranked cues cutting at once (no wait), replayed offline: the cut's frame with a velocity
    term, at B's cues and at a finer set of targets, beside the best any ranking could pick.

    Per trial ``(a, b, i, r)`` of :func:`evaluate.transition_trials`, targets are scored by
    ``w1 E_beat + w2 min(d / s, 1)`` with ``d`` the Kovar distance of the single-frame clouds
    (:func:`_cut_clouds`: pose, plus velocity for ``tau`` > 0) and ``s`` its 95th percentile
    over the library's cue pairs (as the table scales E_pose). The finer set: every frame within
    ``sigma_beats`` of a cue on clips with a beat, E_beat priced by the Gaussian of that offset
    (what g(t) gives between beats), and every frame on free clips (their cue points carry no
    beat). The jump is the single-frame RMS distance after the floor alignment (the rendered
    measure, the same to 0.4 % on these trials), over the random cues' of the same replay.

    Returns
    -------
    ratios : dict
        ``{(tau, "cues" | "fine"): ratio}`` and ``{("oracle", "cues" | "fine"): ratio}``.
    """
    fps = lib.meta["fps"]
    C = len(lib.clips)
    pos = [clip_positions(c) for c in lib.clips]
    cues = [np.round(np.asarray(b) * fps).astype(int) for b in lib.beat_times]
    g = [np.asarray(x, dtype=float) for x in lib.beat_goodness]
    free = [f == "free" for f in (lib.meta.get("beat_fallback") or [None] * C)]
    dist = {}
    for tau in taus:
        for a in range(C):
            xa, ya, w = _cut_clouds(pos[a], cues[a], tau, fps)
            for b in range(C):
                xb, yb, _ = _cut_clouds(pos[b], np.arange(len(pos[b])), tau, fps)
                dist[tau, a, b] = analysis.pose_distance(xa, ya, xb, yb, w, dtype=np.complex128)
    scale = {tau: np.percentile(np.concatenate([dist[tau, a, b][:, cues[b]].ravel() for a in range(C)
                                                for b in range(C) if a != b]), 95) for tau in taus}
    jump = {k: [] for k in [(t, m) for t in (*taus, "oracle") for m in ("cues", "fine")]}
    rnd = []
    for a, b, i, r in trials:
        nb = len(cues[b])
        allowed = np.arange(max(nb - min_tail_beats, 1))
        rnd.append(dist[0.0, a, b][i, cues[b][int(np.random.default_rng(r).integers(0, len(allowed)))]])
        per = float(np.diff(cues[b]).mean())
        tf = int(np.floor(per / 2.0)) if free[b] else int(round(sigma_beats * per))
        off = np.arange(-tf, tf + 1)
        frames = (cues[b][allowed][:, None] + off[None, :]).ravel()
        of = np.tile(off, len(allowed)) / per
        cue_of = np.repeat(allowed, len(off))
        ok = (frames >= 0) & (frames < len(pos[b]))
        frames, of, cue_of = frames[ok], of[ok], cue_of[ok]
        gb = g[b][cue_of] * (1.0 if free[b] else np.exp(-0.5 * (of / sigma_beats) ** 2))
        on_cue = of == 0
        d0 = dist[0.0, a, b][i, frames]
        for tau in taus:
            e = w1 * (1.0 - g[a][i] * gb) + w2 * np.minimum(dist[tau, a, b][i, frames] / scale[tau], 1.0)
            jump[tau, "fine"].append(d0[int(np.argmin(e))])
            k = np.flatnonzero(on_cue)[int(np.argmin(e[on_cue]))]
            jump[tau, "cues"].append(d0[k])
        jump["oracle", "fine"].append(d0.min())
        jump["oracle", "cues"].append(d0[on_cue].min())
    return {k: round(float(np.mean(v) / np.mean(rnd)), 3) for k, v in jump.items()}


def real_crossfade_figures(n_trials: int = 200, seed: int = 0) -> dict:
    """Issue 13's crossfade figures on the real clips of ../shared/data/bvh (none without it).

    Per library (CMU subject 5, Bandai Namco: three clips each, their motion's own beats where
    :func:`analysis.motion_periodicity` trusts them, else free play: cue points every 0.5 s), ``n_trials`` transitions rendered by the mixer (1-beat paced fades, foot lock on; again with linear fades, the baseline) from the
    same random (source clip, beat) for ranked (E_trans) and random cues: pose jump, stance-foot
    jump, foot slide in the fade against the source clips', and the fastest joint of each fade
    frame over the faster deck's fastest joint then. Again with deck A allowed to play on for up
    to a bar (``WAIT_BAR_BEATS``) for a better cut, ranked by the default table and by a table
    of the cut's frame alone (``..._cut_ranked_wait_bar_...``), beside the best any ranking could
    reach in that bar (``..._best_cue_wait_bar_...``). The headline keys are the CMU library's."""
    from kagura.nodes.motion.bvh import read_bvh
    from kagura.nodes.motion.evaluate import transition_quality, transition_trials
    from kagura.runner.errors import InputError

    out = {}
    tau_cv = None   # the velocity term's time scale, chosen on the first library's held-out trials
    for lib_name, files in REAL_LIBRARIES.items():
        paths = [SHARED_BVH / f"{f}.bvh" for f in files]
        if not all(p.is_file() for p in paths):
            continue
        t0 = time.perf_counter()
        clips = [MotionClip(**read_bvh(p)) for p in paths]
        try:
            lib = MotionLibrary(**build_library(clips, smooth_s=0.04, name=lib_name))
        except InputError as e:
            # a library that still cannot be built is reported, not a crash (clips without a
            # steady beat of their own play free since issue 13's third round: the Bandai kick)
            out[f"real_{lib_name}_skipped"] = str(e)
            continue
        tab = TransitionTable(**transition_table(lib))
        q = transition_quality(lib, tab, n_trials=n_trials, seed=seed)
        m = q["methods"]
        # the baseline: the same transitions with linear fades of the asked length
        lin = transition_quality(lib, tab, n_trials=n_trials, seed=seed, paced=False)["methods"]
        # deck A may play on for up to a bar for a better cut (random cues cut where they are):
        # ranked by the seed's window, and by the cut's own frame (the jump the figure measures)
        cut_tab = TransitionTable(**transition_table(lib, window_s=1.0 / lib.meta["fps"], samples=1))
        wait = {name: transition_quality(lib, t, n_trials=n_trials, seed=seed, wait_beats=WAIT_BAR_BEATS,
                                         methods=("e_trans",))["methods"]["e_trans"]
                for name, t in (("", tab), ("cut_", cut_tab))}
        k = f"real_{lib_name}_"
        bounds_bar = ranking_bounds(lib, q["trials"], wait_beats=WAIT_BAR_BEATS)
        waited = {}
        for name, w in wait.items():
            kw = f"{k}{name}ranked_wait_bar_"
            waited.update({kw + "over_random_pose_jump_ratio": round(w["pose_jump_mean"] / m["random"]["pose_jump_mean"], 3),
                           kw + "pose_jump_cm": round(w["pose_jump_mean"], 2),
                           kw + "stance_jump_cm": round(w["stance_jump_mean"], 2),
                           kw + "fade_foot_slide_cm_s": round(w["foot_slide_mean"], 2),
                           kw + "fade_max_speed_over_deck_ratio": round(w["fade_speed_ratio_max"], 3),
                           kw + "mean_wait_s": round(w["wait_s_mean"], 3)})
        waited.update({f"{k}best_cue_wait_bar_over_random_pose_jump_ratio": bounds_bar["best_cue_over_random_pose_jump_ratio"],
                       f"{k}best_frame_wait_bar_over_random_pose_jump_ratio": bounds_bar["best_frame_over_random_pose_jump_ratio"]})
        # cutting at once: a velocity term (its time scale by cross-validation on the first
        # library's other trials, then checked on the rest) and targets between cues
        if tau_cv is None:
            cv = [ranking_at_once(lib, transition_trials(lib, n_trials, s)) for s in CV_SEEDS]
            tau_cv = min(VELOCITY_TAUS_S, key=lambda t: np.mean([c[t, "cues"] for c in cv]))
            out["real_velocity_tau_by_cv_s"] = tau_cv
            out["real_velocity_tau_cv_library"] = lib_name
        once = ranking_at_once(lib, transition_trials(lib, n_trials, seed), taus=sorted({0.0, tau_cv}))
        waited.update({f"{k}at_once_cut_ranked_over_random_pose_jump_ratio": once[0.0, "cues"],
                       f"{k}at_once_velocity_ranked_over_random_pose_jump_ratio": once[tau_cv, "cues"],
                       f"{k}at_once_fine_cut_ranked_over_random_pose_jump_ratio": once[0.0, "fine"],
                       f"{k}at_once_best_cue_replay_over_random_pose_jump_ratio": once["oracle", "cues"],
                       f"{k}at_once_best_fine_target_over_random_pose_jump_ratio": once["oracle", "fine"]})
        out.update({
            k + "transitions": n_trials,
            k + "ranked_pose_jump_cm": round(m["e_trans"]["pose_jump_mean"], 2),
            k + "random_pose_jump_cm": round(m["random"]["pose_jump_mean"], 2),
            k + "ranked_over_random_pose_jump_ratio": round(m["e_trans"]["pose_jump_mean"] / m["random"]["pose_jump_mean"], 3),
            k + "ranked_stance_jump_cm": round(m["e_trans"]["stance_jump_mean"], 2),
            k + "random_stance_jump_cm": round(m["random"]["stance_jump_mean"], 2),
            k + "fade_max_speed_over_deck_ratio": round(m["e_trans"]["fade_speed_ratio_max"], 3),
            k + "fade_p99_speed_over_deck_ratio": round(m["e_trans"]["fade_speed_ratio_p99"], 3),
            k + "random_fade_max_speed_over_deck_ratio": round(m["random"]["fade_speed_ratio_max"], 3),
            k + "linear_fade_max_speed_over_deck_ratio": round(lin["e_trans"]["fade_speed_ratio_max"], 3),
            k + "linear_fade_p99_speed_over_deck_ratio": round(lin["e_trans"]["fade_speed_ratio_p99"], 3),
            k + "fade_stretch_mean_ratio": round(m["e_trans"]["fade_stretch_mean"], 3),
            k + "fade_stretch_max_ratio": round(m["e_trans"]["fade_stretch_max"], 3),
            k + "fade_foot_slide_cm_s": round(m["e_trans"]["foot_slide_mean"], 2),
            k + "linear_fade_foot_slide_cm_s": round(lin["e_trans"]["foot_slide_mean"], 2),
            k + "source_foot_slide_cm_s": round(q["source_foot_slide"], 2),
            **{k + key: v for key, v in ranking_bounds(lib, q["trials"]).items()},
            **waited,
            k + "beat_source": ",".join(lib.meta["beat_source"]),
            k + "beat_confidence": lib.meta["beat_confidence"],
            k + "s": round(time.perf_counter() - t0, 1),
        })
    if "real_cmu_transitions" in out:
        out["real_ranked_over_random_pose_jump_ratio"] = out["real_cmu_ranked_over_random_pose_jump_ratio"]
        out["real_fade_max_speed_over_deck_ratio"] = out["real_cmu_fade_max_speed_over_deck_ratio"]
        out["real_linear_fade_max_speed_over_deck_ratio"] = out["real_cmu_linear_fade_max_speed_over_deck_ratio"]
        out["real_ranked_wait_bar_over_random_pose_jump_ratio"] = out["real_cmu_ranked_wait_bar_over_random_pose_jump_ratio"]
        out["real_cut_ranked_wait_bar_over_random_pose_jump_ratio"] = \
            out["real_cmu_cut_ranked_wait_bar_over_random_pose_jump_ratio"]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", type=int, default=16)
    ap.add_argument("--minutes", type=float, default=3.0)
    ap.add_argument("--fps", type=float, default=60.0)
    ap.add_argument("--bvh", type=Path, default=None, help="loop this real dance instead of synthetic clips")
    ap.add_argument("--queries", type=int, default=2000)
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--traced-memory", action="store_true", help="also trace numpy allocations (a second, untimed pass)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures as one flat JSON object")
    ap.add_argument("--real-transitions", type=int, default=200, help="crossfades rendered per real library (0: none)")
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    seconds = a.minutes * 60.0

    names, parents, offsets = skeleton_100()
    t0 = time.perf_counter()
    if a.bvh:
        clips = [looped_bvh(a.bvh, f"dance{c:02d}", seconds, rng) for c in range(a.clips)]
    else:
        bpms = np.linspace(96, 140, a.clips)
        clips = [synthetic_clip(f"dance{c:02d}", names, parents, offsets, seconds, a.fps, float(bpms[c]), rng)
                 for c in range(a.clips)]
    t_make = time.perf_counter() - t0
    J = len(clips[0].joint_names)

    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2
    t_input_pass = input_pass_floor(clips)
    t0 = time.perf_counter()
    lib = MotionLibrary(**build_library(clips, name="bench"))
    t_analysis = time.perf_counter() - t0
    t0 = time.perf_counter()
    tab = TransitionTable(**transition_table(lib))
    t_table = time.perf_counter() - t0
    rss_after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2
    peak_analysis = peak_table = None
    if a.traced_memory:
        # a second pass under tracemalloc (which slows numpy allocation, so it is not timed)
        tracemalloc.start()
        lib2 = MotionLibrary(**build_library(clips, name="bench"))
        peak_analysis = tracemalloc.get_traced_memory()[1]
        tracemalloc.reset_peak()
        TransitionTable(**transition_table(lib2))
        peak_table = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        del lib2
    n_beats = int(tab.offsets[-1])
    fps = lib.meta["fps"]
    window = max(int(round(tab.meta["window_s"] * fps)), 1)
    per_pair = per_pair_baseline(lib, 300, rng, window, tab.meta["samples"])
    t_table_baseline = per_pair * n_beats * n_beats

    # candidate queries: random source clip, beat and target clip
    C = len(lib.clips)
    qs = [(int(rng.integers(C)), int(rng.integers(C))) for _ in range(a.queries)]
    times = []
    for ca, cb in qs:
        i = int(rng.integers(0, tab.offsets[ca + 1] - tab.offsets[ca]))
        t0 = time.perf_counter()
        candidates(tab, ca, i, cb, k=5)
        times.append(time.perf_counter() - t0)
    q_med, q_p99 = float(np.median(times)), float(np.percentile(times, 99))

    # one mixer frame: two decks playing, crossfader in the middle, blend + FK (+ foot lock)
    m = Mixer(lib.clips[0], MasterClock(120.0), lib, tab)
    for act in ({"do": "load", "deck": "A", "clip": 0}, {"do": "load", "deck": "B", "clip": 1},
                {"do": "play", "deck": "A"}, {"do": "play", "deck": "B"}, {"do": "sync", "deck": "A"},
                {"do": "sync", "deck": "B"}, {"do": "crossfader", "value": 0.5}):
        m.apply(act)
    for _ in range(50):
        m.positions(*m.tick(1 / 60))
    ft, fkt = [], []
    for _ in range(a.frames):
        t0 = time.perf_counter()
        r, q = m.tick(1 / 60)
        m.positions(r, q)
        t1 = time.perf_counter()
        # issue 17's floor, interleaved frame by frame so that load hits both alike
        pose_positions(m.parents, m.offsets, r, q)
        fkt.append(time.perf_counter() - t1)
        ft.append(t1 - t0)
    f_med, f_p99 = float(np.median(ft)), float(np.percentile(ft, 99))
    # frames of paced crossfades (each keeps its joints within 1.5x the decks': more FK)
    m.apply({"do": "crossfader", "value": 0.0})
    m.tick(1 / 60)
    pt = []
    while len(pt) < min(a.frames, 600):
        m.apply({"do": "crossfader", "value": 1.0 - round(m.crossfader), "over": 2.0})
        while m.fading and len(pt) < min(a.frames, 600):
            t0 = time.perf_counter()
            r, q = m.tick(1 / 60)
            m.positions(r, q)
            pt.append(time.perf_counter() - t0)
    r, q = m.pose()
    n = 500
    t0 = time.perf_counter()
    for _ in range(n):
        pose_positions(m.parents, m.offsets, r, q)
    fk_ours = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for _ in range(n):
        fk_loop(m.parents, m.offsets, r, q)
    fk_loop_s = (time.perf_counter() - t0) / n
    rss_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2

    if peak_analysis is not None:
        extra = {"analysis_peak_traced_gb": round(peak_analysis / 1024 ** 3, 3),
                 "table_peak_traced_gb": round(peak_table / 1024 ** 3, 3)}
    else:
        extra = {}
    res = {
        "clips": C, "minutes_per_clip": a.minutes, "fps": fps, "joints": J, "beats_total": n_beats,
        "source": str(a.bvh) if a.bvh else "synthetic",
        "make_clips_s": round(t_make, 3),
        "analysis_s": round(t_analysis, 3),
        "transition_table_s": round(t_table, 3),
        "analysis_plus_table_s": round(t_analysis + t_table, 3),
        "analysis_input_pass_floor_s": round(t_input_pass, 3),
        "analysis_plus_table_over_input_pass_ratio": round((t_analysis + t_table) / t_input_pass, 1),
        "clips_data_gb": round(sum(c.rotations.nbytes + c.root_translation.nbytes for c in clips) / 1024 ** 3, 3),
        "peak_rss_before_analysis_gb": round(rss_before, 3),
        "peak_rss_after_tables_gb": round(rss_after, 3),
        "process_peak_rss_gb": round(rss_gb, 3),
        "table_per_pair_loop_baseline_s": round(t_table_baseline, 1),
        "table_speedup_vs_per_pair_loop_ratio": round(t_table_baseline / t_table, 1),
        "query_median_ms": round(1e3 * q_med, 4), "query_p99_ms": round(1e3 * q_p99, 4),
        "mixer_frame_median_ms": round(1e3 * f_med, 4), "mixer_frame_p99_ms": round(1e3 * f_p99, 4),
        "mixer_frame_over_fk_levels_ratio": round(f_med / float(np.median(fkt)), 3),
        "mixer_paced_fade_frame_median_ms": round(1e3 * float(np.median(pt)), 4),
        "fk_matrix_levels_ms": round(1e3 * fk_ours, 4), "fk_per_joint_loop_ms": round(1e3 * fk_loop_s, 4),
        "fk_speedup_vs_per_joint_loop_ratio": round(fk_loop_s / fk_ours, 1),
        **extra,
        **music_beat_figures(),
        **(real_crossfade_figures(a.real_transitions, a.seed) if a.real_transitions > 0 else {}),
    }
    width = max(map(len, res))
    print("DanceDJ benchmark (machine shared with other jobs: timings are upper bounds)")
    for k, v in res.items():
        print(f"  {k:<{width}}  {v}")
    targets = [("analysis + tables <= 5 s (issue 17; a quiet machine)", res["analysis_plus_table_s"] <= 5.0),
               ("peak memory <= 1 GB (issue 17; whole process, clips included)", res["peak_rss_after_tables_gb"] <= 1.0),
               ("candidate query < 1 ms", res["query_median_ms"] < 1.0),
               ("mixer frame <= 0.15 ms median (issue 17; a quiet machine)", res["mixer_frame_median_ms"] <= 0.15),
               ("mixer frame <= 0.3 ms p99 (issue 17; a quiet machine)", res["mixer_frame_p99_ms"] <= 0.3),
               ("mixer frame <= 1.6x one FK by levels (0.15 / 0.094 ms)", res["mixer_frame_over_fk_levels_ratio"] <= 1.6)]
    if "real_fade_max_speed_over_deck_ratio" in res:
        targets.append(("real fades: no joint above 1.5x the faster deck (issue 13)",
                        res["real_fade_max_speed_over_deck_ratio"] <= 1.5))
        targets.append(("real ranked cues <= 0.5x random pose jump, cutting at once (issue 13)",
                        res["real_ranked_over_random_pose_jump_ratio"] <= 0.5))
        targets.append(("same, deck A playing on up to a bar, ranked by the cut's frame",
                        res["real_cut_ranked_wait_bar_over_random_pose_jump_ratio"] <= 0.5))
    for label, ok in targets:
        print(f"  {'PASS' if ok else 'FAIL'}  {label}")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(res, indent=1))
    return res


if __name__ == "__main__":
    main()
