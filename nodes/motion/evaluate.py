"""Evaluation of the DanceDJ engine: beat accuracy, transition quality, and the seed's figures.

- :func:`beat_accuracy`: mir_eval F-measure of motion beats (and of tracked music beats)
  against the known beats of each dance.
- :func:`transition_quality`: many transitions rendered by the real mixer, with targets
  picked by E_trans, by E_pose alone and at random; pose jump (how far the pose would jump
  at a cut, after the mixer's root alignment) and foot sliding (horizontal speed of feet on
  the floor during the crossfade).
- Figures (PNG, matplotlib Agg): Weight Effort with motion and music beats (seed fig. 5.3),
  the E_beat curve (fig. 5.4), the pose-similarity matrix of two dances (fig. 5.5) and the
  E_trans matrix of a pair at beat resolution.
"""
from __future__ import annotations

import numpy as np

from kagura.runner.errors import InputError
from . import analysis
from .library import best_transition, clip_index, e_trans_block
from .mixer import MasterClock, Mixer
from .skeleton import clip_positions, floor_contact_height, foot_joints, pose_positions

__all__ = ["beat_accuracy", "beat_sources", "transition_quality", "transition_trials", "foot_sliding",
           "plot_weight_effort", "plot_beat_curve", "plot_pose_matrix", "plot_transition_matrix"]


def beat_accuracy(library, tolerance_s: float = 0.07) -> list[dict]:
    """F-measure of each clip's motion beats and music beats against its known beats.

    Parameters
    ----------
    library : MotionLibrary-like
        Clips whose ``meta["music"]["beat_times"]`` holds the ground truth (demo dances).
    tolerance_s : float
        mir_eval's window (its default, 70 ms).

    Returns
    -------
    rows : list of dict
        ``clip, bpm_true, bpm_estimated, motion_beat_f, music_beat_f`` (the latter only when
        the library's beats came from audio), ``n_motion_beats``, ``beat_source``,
        ``beat_confidence`` and ``beat_fallback`` ("none", "music" or "free").
    """
    import mir_eval

    rows = []
    for c, clip in enumerate(library.clips):
        truth = ((clip.meta or {}).get("music") or {}).get("beat_times")
        if truth is None:
            continue
        truth = np.asarray(truth, dtype=float)
        mb = np.asarray(library.motion_beats[c]) / library.meta["fps"]
        row = {"clip": clip.name, "bpm_true": float(clip.meta["music"]["bpm"]),
               "bpm_estimated": float(library.bpm[c]),
               "motion_beat_f": float(mir_eval.beat.f_measure(truth, mb, tolerance_s)),
               "n_motion_beats": int(len(mb))}
        used = beat_sources(library)[c]
        src = used["beat_source"]
        # which beats E_beat used: the motion's own, or the music's where those were weak
        row.update({k: used[k] for k in ("beat_source", "beat_confidence", "beat_fallback")})
        if src not in ("metadata", "motion"):
            row["music_beat_f"] = float(mir_eval.beat.f_measure(truth, np.asarray(library.beat_times[c]), tolerance_s))
        rows.append(row)
    return rows


def beat_sources(library) -> list[dict]:
    """Per clip, which beats the library used and why (every clip, ground truth or not).

    Returns
    -------
    rows : list of dict
        ``clip``, ``beat_source`` (the music's source, "metadata", "motion" or "free"),
        ``beat_confidence`` (of the motion's own beats), ``beat_fallback`` ("none", "music":
        the motion beats are the music's, "free": cue points, no tempo), ``reason``.
    """
    meta = library.meta
    n = len(library.clips)
    return [{"clip": clip.name, "beat_source": (meta.get("beat_source") or ["?"] * n)[c],
             "beat_confidence": (meta.get("beat_confidence") or [None] * n)[c],
             "beat_fallback": (meta.get("beat_fallback") or [None] * n)[c] or "none",
             "reason": (meta.get("beat_confidence_reason") or [""] * n)[c]}
            for c, clip in enumerate(library.clips)]


def foot_sliding(positions: np.ndarray, fps: float, feet, contact_height: float) -> float:
    """Mean horizontal speed of feet while they touch the floor.

    Parameters
    ----------
    positions : np.ndarray [shape=(T, J, 3)]
    fps : float
    feet : list of int
    contact_height : float
        A foot is on the floor when its height is below this in two consecutive frames.

    Returns
    -------
    speed : float
        Units per second (cm/s for kagura's centimetre rigs); 0 when no foot touches.
    """
    p = positions[:, feet]
    v = np.linalg.norm(np.diff(p[:, :, [0, 2]], axis=0), axis=-1) * fps  # (T-1, F)
    on = (p[1:, :, 1] < contact_height) & (p[:-1, :, 1] < contact_height)
    return float(v[on].mean()) if on.any() else 0.0


def transition_quality(library, table, n_trials: int = 200, fade_beats: float = 1.0, seed: int = 0,
                       w1: float = 0.5, w2: float = 0.5, feet=None, min_tail_beats: int = 4,
                       foot_lock: bool = True, paced: bool = True, wait_beats: int = 0, methods=None) -> dict:
    """Render transitions with the mixer and measure pose jump and foot sliding.

    Parameters
    ----------
    library, table : MotionLibrary-like, TransitionTable-like
    n_trials : int
        Random (source clip, target clip, source beat) triples; every method transitions
        from the same ones.
    fade_beats : float
        Crossfade length; deck A plays at its own tempo, deck B is synced to it.
    seed : int
    w1, w2 : float
        E_trans weights for the "e_trans" method ("e_pose" uses 0, 1).
    feet : list of int or None
        Foot joints (default: the library's ``meta["feet"]``, else :func:`skeleton.foot_joints`).
    foot_lock : bool
        The mixer's stance-foot lock during crossfades (on in the product; off measures
        what the transition choice alone does).
    paced : bool
        Paced fades (the mixer's default: the crossfader slows where the blend would outrun
        the decks, up to 4x the asked length); False: linear fades of the asked length.
    wait_beats : int
        The ranked methods may let deck A play on for up to this many beats before the cut
        (:func:`library.best_transition`; the fade then starts from the beat they chose, as if
        A had played there). Random cues cut at the trial's beat: waiting for no reason
        changes nothing about a random target.
    methods : sequence of str or None
        Which of "e_trans", "e_pose", "random" to render (all when None).

    Returns
    -------
    result : dict
        ``methods``: {name: {"pose_jump_mean", "pose_jump_std", "foot_slide_mean",
        "foot_slide_std", "stance_jump_mean", "stance_jump_std", "fade_speed_ratio_max",
        "fade_speed_ratio_p99", "fade_stretch_mean", "fade_stretch_max"}} (see :func:`_render_transition`); ``source_foot_slide`` (the same measure on the untouched clips,
        the floor the transitions are compared with); ``n_trials``, ``fade_beats``,
        ``contact_height``; ``trials`` (per trial numbers); the ranked methods also give
        ``wait_s_mean`` (how long deck A played on before the cut).
    """
    C = len(library.clips)
    if C < 2:
        raise InputError("transition quality needs at least two clips")
    feet = foot_joints(library.clips[0].joint_names, library.meta.get("feet")) if feet is None else list(feet)
    contact = floor_contact_height(library.clips, feet)
    fps = library.meta["fps"]
    nbeats = [len(b) for b in library.beat_times]
    triples = transition_trials(library, n_trials, seed, fade_beats, min_tail_beats)
    methods = {m: w for m, w in {"e_trans": (w1, w2), "e_pose": (0.0, 1.0), "random": None}.items()
               if methods is None or m in methods}
    keys = ("pose_jump", "foot_slide", "stance_jump", "fade_speed_ratio", "fade_stretch", "wait_s")
    out = {m: {k: [] for k in keys} for m in methods}
    trials = []
    for a, b, i, r in triples:
        nb = nbeats[b]
        row = {"a": library.clips[a].name, "b": library.clips[b].name, "i": i}
        for m, w in methods.items():
            if w is None:
                src, j = i, int(np.random.default_rng(r).integers(0, max(nb - min_tail_beats, 1)))
            else:
                best = best_transition(table, a, i, b, wait_beats, w[0], w[1], min_tail_beats,
                                       int(np.ceil(fade_beats)))
                src, j = best["source_beat"], best["beat"]
            got = _render_transition(library, table, a, src, b, j, fade_beats, feet, contact, fps, foot_lock, paced)
            got["wait_s"] = float(library.beat_times[a][src] - library.beat_times[a][i])
            for k in keys:
                out[m][k].append(got[k])
            row[m] = {"j": j, "source_beat": src, **got}
        trials.append(row)
    src = [foot_sliding(clip_positions(c), fps, feet, contact) for c in library.clips]
    return {"methods": {m: {**{f"{k}_{s}": float(f(v[k])) for k in keys[:3] for s, f in (("mean", np.mean), ("std", np.std))},
                            "fade_speed_ratio_max": float(np.max(v["fade_speed_ratio"])),
                            "fade_speed_ratio_p99": float(np.percentile(v["fade_speed_ratio"], 99)),
                            "fade_stretch_mean": float(np.mean(v["fade_stretch"])),
                            "fade_stretch_max": float(np.max(v["fade_stretch"])),
                            "wait_s_mean": float(np.mean(v["wait_s"]))}
                        for m, v in out.items()},
            "source_foot_slide": float(np.mean(src)), "n_trials": n_trials, "fade_beats": fade_beats,
            "contact_height": contact, "trials": trials}


def transition_trials(library, n_trials: int, seed: int = 0, fade_beats: float = 1.0,
                      min_tail_beats: int = 4) -> list[tuple[int, int, int, int]]:
    """The random transitions :func:`transition_quality` renders: ``(a, b, i, r)`` per trial,
    source clip, target clip, source beat and the seed of the random cue's draw (its target
    beat is ``default_rng(r).integers(0, max(len(beats_b) - min_tail_beats, 1))``)."""
    rng = np.random.default_rng(seed)
    C = len(library.clips)
    nbeats = [len(b) for b in library.beat_times]
    triples = []
    for _ in range(n_trials):
        a, b = rng.choice(C, 2, replace=False)
        i = int(rng.integers(1, max(nbeats[a] - min_tail_beats - int(np.ceil(fade_beats)) - 1, 2)))
        triples.append((int(a), int(b), i, int(rng.integers(0, 1 << 30))))
    return triples


def _render_transition(library, table, a, i, b, j, fade_beats, feet, contact, fps, foot_lock, paced=True) -> dict:
    """One crossfade from beat ``i`` of clip ``a`` into beat ``j`` of clip ``b``, rendered by the mixer.

    Returns ``pose_jump`` (RMS joint distance of the two decks' placed poses when B comes in),
    ``stance_jump`` (how far the foot A stands on is from the same foot of B then),
    ``foot_slide`` (:func:`foot_sliding` over the fade) and ``fade_speed_ratio`` (the largest,
    over the fade's frames, of the mix's fastest joint speed over the faster deck's fastest
    joint speed at that frame: above 1 the blend itself moves the body) and ``fade_stretch``
    (the fade's length over the asked one: 1 unless paced). The fade's frames run until the
    crossfader arrives, and one more."""
    clock = MasterClock(library.bpm[a])
    mixer = Mixer(library.clips[a], clock, library, table, foot_lock=foot_lock, feet=feet, contact_height=contact)
    mixer.load("A", a, i)
    da = mixer.deck("A")
    # put the master clock on deck A's beat so A plays on as it would have
    clock.offset = da.beat() - 0.0
    mixer.apply({"do": "play", "deck": "A"})
    mixer.apply({"do": "sync", "deck": "A"})
    mixer.load("B", b, j)
    mixer.apply({"do": "play", "deck": "B"})
    mixer.apply({"do": "sync", "deck": "B"})
    r0, q0 = mixer.pose()
    decks = [mixer.deck("A"), mixer.deck("B")]

    def deck_positions():
        return [pose_positions(mixer.parents, d.local_translations(), *d.world_pose()) for d in decks]

    pa, pb = deck_positions()
    jump = float(np.sqrt(np.mean(np.sum((pa - pb) ** 2, axis=-1))))
    stance = feet[int(np.argmin(pa[feet, 1]))]
    stance_jump = float(np.linalg.norm((pa[stance] - pb[stance])[[0, 2]]))
    over = fade_beats * 60.0 / clock.bpm
    mixer.apply({"do": "crossfader", "value": 1.0, "over": over, "paced": paced})
    pos, dpos = [mixer.positions(r0, q0)], [(pa, pb)]
    n = 0
    while mixer.fading:
        r, q = mixer.tick(1.0 / fps)
        pos.append(mixer.positions(r, q))
        dpos.append(deck_positions())
        n += 1
    r, q = mixer.tick(1.0 / fps)
    pos.append(mixer.positions(r, q))
    dpos.append(deck_positions())
    pos = np.asarray(pos)
    dpos = np.asarray(dpos)  # (n + 1, 2, J, 3)
    v_mix = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max(axis=-1)
    v_deck = np.linalg.norm(np.diff(dpos, axis=0), axis=-1).max(axis=(1, 2))
    ratio = float(np.max(v_mix / np.maximum(v_deck, 1e-9)))
    return {"pose_jump": jump, "stance_jump": stance_jump, "foot_slide": foot_sliding(pos, fps, feet, contact),
            "fade_speed_ratio": ratio, "fade_stretch": n / (over * fps)}


# --------------------------------------------------------------------------- figures
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_weight_effort(library, clip, path, seconds: float | None = 8.0) -> None:
    """Seed fig. 5.3: Weight Effort over time, motion beats (circles), music beats (lines)."""
    plt = _plt()
    c = clip_index(library, clip)
    fps = library.meta["fps"]
    we = library.weight_effort[c]
    t = np.arange(len(we)) / fps
    keep = t <= (seconds or t[-1])
    mb = np.asarray(library.motion_beats[c])
    mb = mb[mb < keep.sum()]
    fig, ax = plt.subplots(figsize=(10, 3.2))
    for bt in library.beat_times[c]:
        if bt <= t[keep][-1]:
            ax.axvline(bt, color="0.8", lw=0.8, zorder=0)
    ax.plot(t[keep], we[keep], color="tab:blue", lw=1.2, label="Weight Effort")
    ax.plot(mb / fps, we[mb], "o", mfc="none", mec="tab:red", ms=8, label="motion beats")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("sum of joint angular speed (rad/s)")
    ax.set_title(f"{library.clips[c].name}: Weight Effort, motion beats and music beats (grey)")
    ax.legend(loc="upper right")
    _save(plt, fig, path)


def plot_beat_curve(library, clip, path, seconds: float | None = 8.0) -> None:
    """Seed fig. 5.4: the E_beat curve g(t) (Gaussian of sigma 0.1 beat around motion beats)."""
    plt = _plt()
    c = clip_index(library, clip)
    fps = library.meta["fps"]
    n = len(library.weight_effort[c])
    t = np.arange(n) / fps
    keep = t <= (seconds or t[-1])
    g = analysis.beat_curve(t, np.asarray(library.motion_beats[c]) / fps, library.beat_times[c],
                            library.meta.get("sigma_beats", 0.1))
    fig, ax = plt.subplots(figsize=(10, 3.0))
    bts = np.asarray(library.beat_times[c])
    ax.plot(t[keep], g[keep], color="tab:purple", lw=1.2, label="g(t)")
    ax.plot(bts[bts <= t[keep][-1]], library.beat_goodness[c][bts <= t[keep][-1]], "s", color="k", ms=4,
            label="g at the tracked music beats")
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("time (s)")
    ax.set_title(f"{library.clips[c].name}: beat agreement curve (sigma = 0.1 beat)")
    ax.legend(loc="lower right")
    _save(plt, fig, path)


def plot_pose_matrix(library, a, b, path, step: int = 3, window_s: float = 1.0 / 3.0, samples: int = 5) -> np.ndarray:
    """Seed fig. 5.5: aligned pose distance between every pair of frames of two dances
    (white = similar). Returns the matrix [shape=(Ta / step, Tb / step)]."""
    plt = _plt()
    a, b = clip_index(library, a), clip_index(library, b)
    fps = library.meta["fps"]
    win = max(int(round(window_s * fps)), 1)
    ca, cb = library.clips[a], library.clips[b]
    fa = np.arange(0, len(ca.rotations), step)
    fb = np.arange(0, len(cb.rotations), step)
    xa, ya, w = analysis.pose_windows(clip_positions(ca), fa, win, samples)
    xb, yb, _ = analysis.pose_windows(clip_positions(cb), fb, win, samples)
    d = analysis.pose_distance(xa, ya, xb, yb, w)
    fig, ax = plt.subplots(figsize=(6, 5.2))
    im = ax.imshow(d, origin="lower", cmap="gray_r", aspect="auto",
                   extent=[0, len(cb.rotations) / fps, 0, len(ca.rotations) / fps])
    fig.colorbar(im, ax=ax, label="aligned RMS joint distance (cm)")
    ax.set_xlabel(f"{cb.name} time (s)")
    ax.set_ylabel(f"{ca.name} time (s)")
    ax.set_title("pose similarity (Kovar et al. 2002)")
    _save(plt, fig, path)
    return d


def plot_transition_matrix(library, table, a, b, path, w1: float = 0.5, w2: float = 0.5) -> None:
    """E_trans from every beat of ``a`` to every beat of ``b`` (blue small, red large), with
    the best target per source beat marked."""
    plt = _plt()
    a, b = clip_index(library, a), clip_index(library, b)
    e = e_trans_block(table, a, b, w1, w2)
    fig, ax = plt.subplots(figsize=(6, 5.2))
    im = ax.imshow(e, origin="lower", cmap="coolwarm", aspect="auto", vmin=0, vmax=max(float(e.max()), 1e-6))
    ax.plot(np.argmin(e, axis=1), np.arange(len(e)), "k.", ms=4, label="best target")
    fig.colorbar(im, ax=ax, label=f"E_trans (w1={w1:g}, w2={w2:g})")
    ax.set_xlabel(f"beat of {library.clips[b].name}")
    ax.set_ylabel(f"beat of {library.clips[a].name}")
    ax.set_title("transition function, eq. 5.1")
    ax.legend(loc="upper right")
    _save(plt, fig, path)
