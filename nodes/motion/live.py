"""Live DanceDJ (seed section 5.5): the mixer driven frame by frame, and its recording.

:class:`LiveMixer` wraps :class:`~kagura.nodes.motion.mixer.Mixer` for the live loop: each
frame it applies the controller's actions, advances the mixer by one frame and describes
what the three columns of the seed's screen show (left deck, right deck, the mix), with
each deck's E_trans timeline against the other deck and the CUE candidates.
:class:`LiveRecorder` keeps the mix and the applied actions; the action log is a set file
that :func:`kagura.nodes.motion.sets.render_set` renders to exactly the recorded poses.

Equivalence with offline sets. A live frame ``f`` applies its actions and then advances
the mixer from frame ``f - 1`` (frame 0 applies and shows the pose), which is the order of
:func:`~kagura.nodes.motion.sets.render_set`; the log stamps each action with its frame's
time ``f * dt``, so rendering the log replays the same calls in the same frames. Actions
the mixer rejects are counted and reported in the frame, never logged, never fatal.
"""
from __future__ import annotations

import numpy as np

from kagura.runner.errors import InputError
from .mixer import MasterClock, Mixer, check_action
from .skeleton import pose_positions

__all__ = ["LiveMixer", "LiveRecorder"]


class LiveMixer:
    """The DanceDJ mixer in the live loop.

    Parameters
    ----------
    library : MotionLibrary-like
    table : TransitionTable-like or None
        For CUE best, the timelines and the best-cue hints.
    music : dict or None
        ``{"bpm", "beat_times", ...}``: the master clock follows its beat grid (as
        :func:`~kagura.nodes.motion.sets.render_set`); None: the first clip's tempo.
    bpm : float or None
        Master tempo from the first frame (a ``master_bpm`` action at frame 0).
    decks : dict or None
        Clips loaded at frame 0, e.g. ``{"A": "bounce", "B": "wave"}``; default: the
        library's first clip on deck A (the mixer always shows a dancer).
    actions : list of dict or None
        More actions applied at frame 0 (e.g. ``{"do": "play", "deck": "A"}``).
    meters_per_unit : float
        The library's length unit in metres (demo and BVH dances: centimetres) for the
        frame's positions.
    fps : float
        The mixer's frame rate: it steps ``1 / fps`` at a time. The loop must run at this rate
        (or at a divisor of it: at 30 fps a 60 fps mixer steps twice per tick); frames a
        real-time loop drops are stepped through, so the recording has every frame.
    """

    def __init__(self, library, table=None, music: dict | None = None, bpm: float | None = None,
                 decks: dict | None = None, actions: list | None = None, meters_per_unit: float = 0.01,
                 fps: float = 60.0):
        self.library = library
        self.table = table
        self.music = music
        if music is not None:
            clock = MasterClock(float(music["bpm"]), np.asarray(music["beat_times"], dtype=float))
        else:
            clock = MasterClock(float(library.bpm[0]))
        self.mixer = Mixer(library.clips[0], clock, library, table)
        skel = library.clips[0]
        self.joints = list(skel.joint_names)
        self.parents = [int(p) for p in np.asarray(skel.parents)]
        self.scale = float(meters_per_unit)
        start = [{"do": "master_bpm", "value": float(bpm)}] if bpm is not None else []
        for name, clip in (decks if decks is not None else {"A": 0}).items():
            start.append({"do": "load", "deck": name, "clip": clip})
        if not any(a["do"] == "load" for a in start):
            raise InputError("the live mixer needs a clip on a deck at the start (decks: {A: <clip>})")
        self._start = start + [dict(a) for a in (actions or [])]
        # the start's actions come from the node's parameters: a typo there is the user's
        # mistake, refused before the show rather than shown as a rejected control
        from .library import clip_index

        for k, a in enumerate(self._start):
            where = f"decks param ({a['deck']})" if k < len(start) and a["do"] == "load" else \
                f"actions param, action {k - len(start) + 1}"
            try:
                check_action(a)
                if a["do"] == "load":
                    clip_index(library, a["clip"])
            except InputError as e:
                raise InputError(f"motion.live_mixer {where}: {e}") from None
        self.frame = -1
        # the mixer's own step, 1 / fps as the loop and render_set compute it, so a recorded
        # show renders offline with the same arithmetic
        self.fps = float(fps)
        self.dt = 1.0 / self.fps
        self.n_errors = 0
        self.n_actions = 0
        self._hints = {}
        self._pair_costs = {}     # deck -> (clip pair + weights, E_trans block, its sorted values)

    def step(self, t: float, actions: list) -> dict:
        """Apply this frame's actions, advance to time ``t`` and describe the frame.

        Parameters
        ----------
        t : float
            The loop's frame time (``frame / fps``).
        actions : list of dict
            ``Mixer.apply`` actions; ``source`` (where the action came from) is kept for
            error messages only.

        Returns
        -------
        frame : dict
            See the module docs of :mod:`kagura.nodes.motion.live` and ``docs/live.md``
            (the browser view's schema), plus ``"frame"`` (index), ``"pose"`` (the mixer
            frames this call produced: ``root_translation`` [shape=(n, 3)] and ``rotations``
            [shape=(n, J, 4)], in the library's units: for recorders) and ``"n_errors"``.
        """
        if self.frame < 0:
            if t > 1e-9:
                raise InputError(f"the live mixer must start at t = 0, got t = {t}")
            f, n_steps = 0, 0
            actions = self._start + list(actions)
        else:
            f = int(round(t / self.dt))
            if abs(t / self.dt - f) > 1e-6:
                raise InputError(f"the live mixer runs at {1.0 / self.dt:g} fps (its fps parameter) but got frame "
                                 f"time {t:.6f} s, off its frame grid: set fps to the loop's rate (kagura live --fps)")
            n_steps = f - self.frame  # > 1 when a real-time loop dropped frames, or ran at a divisor rate
            if n_steps < 1:
                raise InputError(f"the live mixer got frame time {t} after frame {self.frame}")
        applied, errors = [], []
        for a in actions:
            args = {k: v for k, v in a.items() if k != "source"}
            try:
                self.mixer.apply(args)
            except (InputError, TypeError, ValueError, KeyError) as e:
                # a bad control never stops the show: report it on the frame, count it
                self.n_errors += 1
                where = f"{a['source']}: " if "source" in a else ""
                errors.append(f"{where}frame {f}: {args}: {e}")
                continue
            applied.append(args)
        self.n_actions += len(applied)
        m = self.mixer
        if n_steps == 0:
            poses = [m.pose()]
        else:
            poses = [m.tick(self.dt) for _ in range(n_steps)]
        self.frame = f
        root, rot = poses[-1]
        mix = m.positions(root, rot) * self.scale
        decks = {name: self._deck(name) for name in ("A", "B")}
        return {"t": float(t), "fps": self.fps, "joints": self.joints,
                "parents": self.parents, "mix": mix, "decks": decks, "crossfader": float(m.crossfader),
                # the grid's tempo (regression over its beats), not its local slope: tracked
                # beats jitter by a hop, which would make the display flicker by +-3 BPM
                "master": {"bpm": float(m.clock.bpm),
                           "beat": float(m.clock.beat(m.t))},
                "best_cue": {name: self._hint(name)[1] for name in ("A", "B")},
                "actions": applied, "errors": errors,
                "frame": f, "n_errors": self.n_errors,
                "pose": {"root_translation": np.array([p[0] for p in poses]),
                         "rotations": np.array([p[1] for p in poses])}}

    def _deck(self, name: str) -> dict:
        m = self.mixer
        d = m.decks[name]
        if d.clip is None:
            return {"positions": None, "clip": None, "title": "", "duration_s": 0.0, "bpm": 0.0, "beat": 0.0,
                    "n_beats": 0, "playing": False, "synced": False, "speed": float(d.speed), "weight": 0.0,
                    "timeline": None}
        root, rot = d.world_pose()
        c = d.clip_index
        clip_bpm = float(self.library.bpm[c]) if c is not None else 0.0
        master_bpm = float(m.clock.bpm)
        meta = d.clip.meta or {}
        return {"positions": pose_positions(m.parents, m.offsets, root, rot) * self.scale,
                "clip": d.clip.name, "title": str(meta.get("title", d.clip.name)),
                "duration_s": float(d.duration), "bpm": master_bpm if d.synced else clip_bpm * d.speed,
                "beat": float(d.beat()), "n_beats": 0 if d.beats is None else int(len(d.beats)),
                "playing": bool(d.playing), "synced": bool(d.synced), "speed": float(d.speed),
                "weight": float(m.weight(name)), "timeline": self._hint(name)[0]}

    def _hint(self, name: str):
        """(timeline, best cue) of deck ``name`` against the other deck's next beat.

        The timeline is E_trans (eq. 5.1) from the other deck's next beat to every beat of
        this deck's clip, as its rank among all the beat pairs of the two clips (0 = the
        smoothest cut between them, 1 = the worst). The seed colours it blue (small) to red
        (large), and raw E_trans values crowd the middle of 0..1 (every cell the same purple
        on the screen); the rank spreads them over the whole colour ramp while keeping one
        meaning for every row of the pair and every pinch-fader setting. Cached until one of
        its inputs changes (once a beat), which keeps the tick cheap."""
        from .library import e_trans_block

        m = self.mixer
        me, other = m.decks[name], m.decks["B" if name == "A" else "A"]
        if self.table is None or me.clip_index is None or other.clip_index is None:
            return None, None
        key = (me.clip_index, other.clip_index, other.current_beat(), m.w1, m.w2)
        hit = self._hints.get(name)
        if hit is None or hit[0] != key:
            pair = (other.clip_index, me.clip_index, m.w1, m.w2)
            if self._pair_costs.get(name, (None,))[0] != pair:
                block = e_trans_block(self.table, other.clip_index, me.clip_index, m.w1, m.w2)
                self._pair_costs[name] = (pair, block, np.sort(block, axis=None))
            _, block, ranked = self._pair_costs[name]
            row = block[min(other.current_beat(), len(block) - 1)]
            rank = np.searchsorted(ranked, row, side="left") / max(len(ranked) - 1, 1)
            try:
                best = int(m.best_cue(name))
            except InputError:
                best = None
            hit = self._hints[name] = (key, [float(x) for x in np.clip(rank, 0.0, 1.0)], best)
        return hit[1], hit[2]


class LiveRecorder:
    """Collects a live mix: every frame's pose and the applied actions with their times."""

    def __init__(self):
        self.roots: list = []
        self.rotations: list = []
        self.actions: list = []
        self.fps = None

    def add(self, frame: dict) -> None:
        """Record one frame dict of :meth:`LiveMixer.step`."""
        pose = frame["pose"]
        self.roots.append(np.asarray(pose["root_translation"], dtype=float))
        self.rotations.append(np.asarray(pose["rotations"], dtype=float))
        if frame.get("fps"):
            self.fps = float(frame["fps"])
        t = float(frame["t"])
        for a in frame["actions"]:
            self.actions.append({"at": t, **{k: v for k, v in a.items() if k != "source"}})

    @property
    def n_frames(self) -> int:
        return int(sum(len(r) for r in self.roots))

    def arrays(self):
        """root_translation [shape=(T, 3)], rotations [shape=(T, J, 4)]."""
        if not self.roots:
            raise InputError("nothing was recorded: the live loop ran no frame")
        return np.concatenate(self.roots), np.concatenate(self.rotations)

    def set_document(self, fps: float | None = None, name: str = "live_set") -> dict:
        """The recording as a set file document (``kagura_set: 1``) for ``motion.offline_set``.

        ``duration`` is half a frame past the last frame, so the render has exactly as many
        frames as the recording (``floor(duration * fps) + 1``) whatever the rounding.
        """
        fps = float(fps or self.fps or 60.0)
        n = self.n_frames
        return {"kagura_set": 1, "name": name, "fps": fps, "duration": (n - 0.5) / fps,
                "actions": [_plain(a) for a in self.actions]}


def _plain(a: dict) -> dict:
    """An action with numpy scalars turned into Python values (for YAML)."""
    out = {}
    for k, v in a.items():
        if isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out
