"""The DanceDJ two-deck mixer (seed section 5.3, table 5.1), as plain time-driven classes.

A :class:`Deck` plays one dance: PLAY/pause, a tempo fader (speed), SYNC (lock the dance's
tempo and beat phase to the master clock), a turntable (scrub a few frames) and CUE (jump
to a beat). The :class:`Mixer` holds two decks and a crossfader that blends them per joint
by SLERP. The live controller and offline sets drive the same objects with the same
actions (:meth:`Mixer.apply`), so a recorded set renders exactly what a live one showed.

Root alignment. Each deck maps its clip's root into the world through an *anchor* (a yaw
about the vertical and a floor translation). While a deck is silent (crossfader weight 0)
its anchor is refitted every tick so its whole pose best covers the mix's (Kovar's floor
alignment of the joints); when the fader brings it in, nothing jumps or slides. The blend
keeps each joint on the arc it started on (no shortest-arc flips inside a fade) until its
decks turn 180 degrees apart, where the joint is handed over to deck B with a fading offset
(``fade="paced"``, the default), and a deck does not wrap its loop while a fade is under way. A deck also
re-anchors itself when its playhead jumps (CUE, loop wrap), so its own root continues.
During a crossfade the stance foot is held on the floor (``foot_lock``): blended legs on a
blended root would otherwise skate.

Paced fades. Blending two poses over a fade of weight w(t) adds ``w'(t) (p_B - p_A)`` to every
joint's velocity: a 30 cm pose gap crossed in half a second moves a hand 13x faster than either
dancer does. A timed crossfade (``over``) is therefore *paced* by default: each frame the
crossfader advances at most as fast as asked, and no faster than keeps the mix's fastest joint
within ``fade_speed_cap`` (1.5) times the faster deck's fastest joint in that frame
(:func:`fade_step`), so the blend hides inside the dancers' own motion. A fade stretches to at
most ``fade_stretch`` (4) times its asked length; past that it goes at the rate that ends it
then (the cap gives way). Where the blend itself outruns the cap at a crossfader that hardly
moves (per-joint blending breaks the decks' cancelling twists), the mix follows the blend at
the cap's speed and the fade ends when it has caught up (:meth:`Mixer._follow`). ``paced:
false`` on the action (or ``Mixer(fade="linear")``) keeps the plain linear fade of the asked
length.
"""
from __future__ import annotations

import bisect
import collections
import math

import numpy as np

from kagura.runner.errors import InputError
from kagura.nodes.core import quat
from .skeleton import (floor_contact_height, foot_contacts, foot_joints, frame_at, leg_chain, pose_positions,
                       reach_foot, translations_at)

__all__ = ["MasterClock", "Deck", "Mixer", "ACTIONS", "ACTION_ARGS", "check_action", "fade_step", "slerp_along"]

_UP = np.array([0.0, 1.0, 0.0])
#: actions :meth:`Mixer.apply` understands, with their arguments
ACTIONS = {
    "load": "deck, clip (name or index), target (optional beat to cue, default 0)",
    "play": "deck", "pause": "deck", "toggle": "deck",
    "speed": "deck, value (playback rate, 1 = the dance's own tempo)",
    "sync": "deck, value (true/false; default true)",
    "scrub": "deck, value (frames, may be negative): the turntable",
    "cue": "deck, target (beat index or 'best': the best E_trans target from the other deck), "
           "within (optional, beats, with 'best': the other deck may play on that many beats for a "
           "better cut; the cue, and a crossfade asked meanwhile, wait for it)",
    "crossfader": "value in [0, 1] (0 = deck A, 1 = deck B), over (seconds, optional ramp), "
                  "paced (optional, default true: the ramp slows where the blend would outrun the decks)",
    "weights": "w1, w2 of E_trans (the pinch fader)",
    "master_bpm": "value",
    "master_phase": "beat, at (seconds, optional: default now): the master is at that beat then, tempo kept",
}
#: per action, the keys it needs and the keys it may carry besides ``do`` (others are typos)
ACTION_ARGS = {
    "load": (("deck", "clip"), ("target",)), "play": (("deck",), ()), "pause": (("deck",), ()),
    "toggle": (("deck",), ()), "speed": (("deck", "value"), ()), "sync": (("deck",), ("value",)),
    "scrub": (("deck", "value"), ()), "cue": (("deck",), ("target", "value", "within")),
    "crossfader": (("value",), ("over", "paced")), "weights": (("w1", "w2"), ()), "master_bpm": (("value",), ()),
    "master_phase": (("beat",), ("at",)),
}


def check_action(action: dict, extra_keys=()) -> None:
    """Refuse an action that cannot run, before it runs (a set is checked whole at load).

    Parameters
    ----------
    action : dict
        As :meth:`Mixer.apply` takes it.
    extra_keys : iterable of str
        Keys the caller itself consumes (a set's ``beat``, ``at``, ``over_beats``).

    Raises
    ------
    InputError
        An unknown action or key (naming the closest known one: ``over_beat`` -> ``over_beats``),
        a missing argument, a deck other than A and B, or a clip that is neither a name (a
        string) nor an index (an integer).
    """
    import difflib

    act = action.get("do")
    if act not in ACTIONS:
        near = difflib.get_close_matches(str(act), ACTIONS, 1)
        raise InputError(f"unknown mixer action {act!r}{f' (did you mean {near[0]!r}?)' if near else ''}; "
                         f"actions: {', '.join(ACTIONS)}")
    needs, may = ACTION_ARGS[act]
    known = set(needs) | set(may) | set(extra_keys) | {"do"}
    for key in action:
        if key not in known:
            near = difflib.get_close_matches(str(key), sorted(known - {"do"}), 1)
            raise InputError(f"action {act!r}: unknown key {key!r}{f' (did you mean {near[0]!r}?)' if near else ''}; "
                             f"{act} takes {ACTIONS[act]}")
    missing = [k for k in needs if k not in action]
    if missing:
        raise InputError(f"action {act!r} needs {', '.join(missing)} ({ACTIONS[act]})")
    if "deck" in action and action["deck"] not in ("A", "B"):
        raise InputError(f"action {act!r}: no deck {action['deck']!r}; decks are A and B")
    clip = action.get("clip")
    if act == "load" and (isinstance(clip, bool) or not isinstance(clip, (str, int))):
        raise InputError(f"action 'load': clip must be a clip name (a string) or an index, got {clip!r}")


class MasterClock:
    """The music's beat position over time (the DJ's tempo, from beat tracking or Link).

    Parameters
    ----------
    bpm : float
        Tempo used when no beat grid is given, and beyond the grid's ends.
    beat_times : np.ndarray [shape=(B,)] or None
        The music's beats in seconds (beat 0 at ``beat_times[0]``).
    """

    def __init__(self, bpm: float, beat_times=None):
        if not bpm > 0:
            raise InputError(f"master tempo must be positive, got {bpm}")
        self.bpm = float(bpm)
        self.offset = 0.0
        self.beat_times = None if beat_times is None else np.asarray(beat_times, dtype=float)
        if self.beat_times is not None and len(self.beat_times) < 2:
            raise InputError("a master beat grid needs at least 2 beats")

    def beat(self, t: float) -> float:
        """Fractional beat position at time ``t`` seconds."""
        if self.beat_times is None:
            return t * self.bpm / 60.0 + self.offset
        return _beat_at(t, self._grid)

    def beats_per_second(self, t: float) -> float:
        """Local tempo in beats per second (the grid's slope around ``t``)."""
        if self.beat_times is None:
            return self.bpm / 60.0
        return (_beat_at(t + 0.005, self._grid) - _beat_at(t - 0.005, self._grid)) / 0.01

    @property
    def beat_times(self):
        return self._beat_times

    @beat_times.setter
    def beat_times(self, value):
        self._beat_times = value
        self._grid = None if value is None else value.tolist()

    def set_bpm(self, bpm: float, t: float) -> None:
        """Change tempo from time ``t`` on: drops the beat grid, keeps the beat position."""
        if not bpm > 0:
            raise InputError(f"master tempo must be positive, got {bpm}")
        b = self.beat(t)
        self.beat_times = None
        self.bpm = float(bpm)
        self.offset = b - t * self.bpm / 60.0

    def set_phase(self, beat: float, t: float) -> None:
        """Put the master at beat ``beat`` at time ``t``, keeping the tempo (a MIDI clock follower
        aligns the master's beat with the DJ's; synced decks catch up through their sync gain,
        so the jump is never seen). Drops the beat grid: its tempo, :attr:`bpm`, goes on."""
        self.beat_times = None
        self.offset = float(beat) - float(t) * self.bpm / 60.0


class Deck:
    """One deck: a dance clip and its playhead.

    Parameters
    ----------
    name : str
        "A" or "B" (shown in errors).
    clip : MotionClip-like or None
    beat_times : np.ndarray [shape=(B,)] or None
        The clip's music beats (seconds in the clip), for SYNC and CUE.
    loop : bool
        Wrap from the last beat back to the first (a whole number of beats, so the phase
        stays locked); otherwise stop at the end.
    sync_gain : float
        Phase correction per beat of error: the error decays with a time constant of
        ``1 / sync_gain`` beats, without the jump a hard phase reset would cause.
    """

    def __init__(self, name: str = "A", clip=None, beat_times=None, loop: bool = True, sync_gain: float = 2.0):
        self.name = name
        self.loop = loop
        self.sync_gain = float(sync_gain)
        self.clip = None
        self.clip_index = None
        self.playing = False
        self.speed = 1.0
        self.synced = False
        self.free = False
        self.rate = 0.0
        self._anchor_yaw = quat.identity()
        self._anchor_m = (None, None)     # (the anchor's quaternion, its rotation matrix)
        self._anchor_t = np.zeros(3)
        self._memo = None
        self._grid = None
        self._jumped = False
        #: counts the playhead's jumps (load, CUE, loop wrap): the mixer restarts a blend's
        #: quaternion hemispheres for a deck whose playhead jumped
        self.epoch = 0
        #: set by the mixer while a crossfade is under way: the loop does not wrap then (a wrap
        #: is a pose jump, heard through the blend), the deck plays on past its loop end
        self.hold_loop = False
        if clip is not None:
            self.load(clip, beat_times)

    # ---------------------------------------------------------------- controls
    def load(self, clip, beat_times=None, beat: int = 0, clip_index=None, free: bool = False) -> None:
        """Put a clip on the deck, paused, at beat ``beat``.

        ``free``: the clip has no beat of its own or of music (a library's ``beat_fallback``
        "free"); its beat times are cue points, and SYNC leaves it at its own speed."""
        self.clip = clip
        self.free = bool(free)
        self.clip_index = clip_index
        bt = beat_times if beat_times is not None else ((clip.meta or {}).get("music") or {}).get("beat_times")
        self.beats = None if bt is None else np.asarray(bt, dtype=float)
        if self.beats is not None and len(self.beats) < 2:
            self.beats = None
        self.duration = (len(clip.rotations) - 1) / clip.fps
        self.loop_points = (float(self.beats[-1]), float(self.beats[0])) if self.beats is not None \
            else (self.duration, 0.0)
        self.position = 0.0
        self.playing = False
        if self.beats is not None:
            self.cue(beat)
        self._jumped = True
        self.epoch += 1

    def set_loop(self, end_beat: int, start_beat: int) -> None:
        """Loop from music beat ``end_beat`` back to ``start_beat`` (whole beats keep the phase)."""
        self._need()
        if self.beats is None or not 0 <= start_beat < end_beat < len(self.beats):
            raise InputError(f"deck {self.name}: loop beats must satisfy 0 <= start < end < number of beats, "
                             f"got start {start_beat}, end {end_beat}")
        self.loop_points = (float(self.beats[end_beat]), float(self.beats[start_beat]))

    def _need(self):
        if self.clip is None:
            raise InputError(f"deck {self.name} has no clip loaded")

    def play(self) -> None:
        self._need()
        self.playing = True

    def pause(self) -> None:
        self.playing = False

    def toggle(self) -> None:
        self.pause() if self.playing else self.play()

    def set_speed(self, value: float) -> None:
        """Tempo fader: playback rate relative to the dance's own tempo (ignored while synced)."""
        if not 0.0 < value <= 4.0:
            raise InputError(f"deck {self.name}: speed must be in (0, 4], got {value}")
        self.speed = float(value)

    def sync(self, on: bool = True) -> None:
        """Phase-lock to the master clock; a free clip (no beat to lock) keeps its own speed."""
        self._need()
        if on and self.beats is None:
            raise InputError(f"deck {self.name}: clip {self.clip.name!r} has no beat grid to sync")
        self.synced = bool(on)

    def scrub(self, frames: float) -> None:
        """Turntable: move the playhead by a few frames (the root follows the clip)."""
        self._need()
        self.position = float(np.clip(self.position + frames / self.clip.fps, 0.0, self.duration))

    def cue(self, beat: int) -> None:
        """Jump to the clip's music beat ``beat``."""
        self._need()
        if self.beats is None:
            raise InputError(f"deck {self.name}: clip {self.clip.name!r} has no beat grid to cue")
        if not 0 <= beat < len(self.beats):
            raise InputError(f"deck {self.name}: beat {beat} is outside clip {self.clip.name!r} "
                             f"(beats 0..{len(self.beats) - 1})")
        self.position = float(min(self.beats[int(beat)], self.duration))
        self._jumped = True
        self.epoch += 1

    # ---------------------------------------------------------------- state
    def beat(self) -> float:
        """The playhead's fractional beat on the clip's music."""
        if self.beats is None:
            return 0.0
        if self._grid is None or self._grid[0] is not self.beats:
            self._grid = (self.beats, self.beats.tolist())
        return _beat_at(self.position, self._grid[1])

    def current_beat(self) -> int:
        """Index of the nearest music beat at or after the playhead (the next transition point)."""
        if self.beats is None:
            return 0
        return int(min(np.ceil(self.beat() - 1e-6), len(self.beats) - 1))

    def local_pose(self):
        """Clip-space root position [shape=(3,)] and local rotations [shape=(J, 4)] at the playhead."""
        # memoised per playhead position: a tick asks for it up to three times
        if self._memo is None or self._memo[0] != self.position or self._memo[1] is not self.clip:
            self._memo = (self.position, self.clip, *frame_at(self.clip, self.position))
        return self._memo[2], self._memo[3]

    def local_translations(self) -> np.ndarray:
        """Local joint offsets [shape=(J, 3)] at the playhead (the clip's rest offsets when its
        joints do not translate)."""
        return translations_at(self.clip, self.position)

    def world_pose(self):
        """Root position, root rotation and local rotations through the deck's anchor."""
        root, rot = self.local_pose()
        rot = rot.copy()
        rot[0] = quat.mul(self._anchor_yaw, rot[0])
        if self._anchor_m[0] is not self._anchor_yaw:
            self._anchor_m = (self._anchor_yaw, quat.to_matrix(self._anchor_yaw))
        return self._anchor_m[1] @ root + self._anchor_t, rot

    def anchor_to(self, root_xz_target: np.ndarray, heading: float) -> None:
        """Refit the anchor so the deck's root sits at ``root_xz_target`` (floor position, y
        ignored) facing ``heading`` (radians about +Y)."""
        root, rot = self.local_pose()
        yaw = heading - float(quat.yaw(rot[0]))
        self._anchor_yaw = quat.from_axis_angle(_UP, yaw)
        t = np.asarray(root_xz_target, dtype=float) - quat.rotate(self._anchor_yaw, root)
        t[1] = 0.0
        self._anchor_t = t

    def settle_at(self, root_xz_target: np.ndarray, heading: float) -> None:
        """:meth:`anchor_to`, and the last jump is absorbed (:attr:`jumped` clears): the mixer
        places a deck this way when it follows the mix or comes in after a CUE."""
        self.anchor_to(root_xz_target, heading)
        self._jumped = False

    def settle_onto(self, positions: np.ndarray) -> None:
        """Place the deck so its pose best covers ``positions`` [shape=(J, 3)] (world joint
        positions of the mix, on the clip's skeleton), by :func:`analysis.floor_alignment`: a
        yaw and a floor shift composed onto the anchor. The jump is absorbed (:attr:`jumped`
        clears)."""
        from .analysis import floor_alignment

        mine = pose_positions(self.clip.parents, self.local_translations(), *self.world_pose())
        yaw, c_from, c_to = floor_alignment(positions, mine)
        r = quat.from_axis_angle(_UP, yaw)
        self._anchor_yaw = quat.mul(r, self._anchor_yaw)
        t = quat.rotate(r, self._anchor_t - c_from) + c_to
        t[1] = 0.0
        self._anchor_t = t
        self._jumped = False

    def shift_anchor(self, offset: np.ndarray) -> None:
        """Move the anchor by ``offset`` [shape=(3,)] in world space (the mixer's foot-lock
        correction, kept when a crossfade ends)."""
        self._anchor_t = self._anchor_t + np.asarray(offset, dtype=float)

    @property
    def jumped(self) -> bool:
        """The playhead jumped (a load or CUE) and the deck was not placed since: the mixer
        re-anchors it to the mix before it is heard."""
        return self._jumped

    def advance(self, dt: float, t_master: float, clock: MasterClock | None) -> None:
        """Move the playhead by ``dt`` seconds of wall time starting at master time ``t_master``."""
        if self.clip is None or not self.playing:
            self.rate = 0.0
            return
        rate = self.speed
        if self.synced and clock is not None and self.beats is not None and not self.free:
            b = self.beat()
            k = min(max(math.floor(b), 0), len(self.beats) - 2)
            grid = self._grid[1]
            clip_bps = 1.0 / (grid[k + 1] - grid[k])
            err = (clock.beat(t_master) - b + 0.5) % 1.0 - 0.5
            corr = min(max(self.sync_gain * err, -0.5), 0.5)
            rate = clock.beats_per_second(t_master) * (1.0 + corr) / clip_bps
        self.rate = rate
        pos = self.position + rate * dt
        end, start = self.loop_points
        if pos > self.duration or (self.loop and pos > end and not self.hold_loop):
            if self.loop:
                before_root, before_rot = self.world_pose()
                # past the loop end while held: wrap from where the deck is (the clip ran out)
                end = min(max(end, self.position), self.duration)
                pos = start + (pos - end) % max(end - start, 1e-6)
                self.position = pos
                self.epoch += 1
                # continue the root from where the deck was, in place and heading
                self.anchor_to(before_root, float(quat.yaw(before_rot[0])))
                return
            pos = self.duration
            self.playing = False
        self.position = pos


class Mixer:
    """Two decks, a crossfader and the master clock; produces the audience's pose.

    Parameters
    ----------
    skeleton : MotionClip-like
        Any clip on the library's skeleton (its parents and offsets drive FK).
    clock : MasterClock
    library : MotionLibrary-like or None
        For ``load`` by clip name and for beat grids.
    table : TransitionTable-like or None
        For ``cue best``.
    foot_lock : bool
        Hold the stance foot on the floor during a crossfade.
    feet : list of int or None
        Foot joints (default: the library's, else found by name).
    contact_height : float or None
        Height below which a foot is planted (default: from the library's clips).
    contact_speed : float or None
        A planted foot also moves slower than this (units per second; default half a leg
        length per second): contacts come from each deck's data, height and speed
        (:func:`skeleton.foot_contacts`).
    fade : str
        "paced" (the default): timed crossfades are paced (:func:`fade_step`) unless an action
        says ``paced: false``, and a joint whose decks turn 180 degrees apart is handed over
        to deck B (:meth:`_freeze`). "linear": the fades of issue 13's third round, linear
        ramps of the asked length (unless an action says ``paced: true``) and every joint
        blended along the arc it started on, the long way round if the decks turn past 180.
    fade_speed_cap : float
        A paced fade keeps the mix's fastest joint within this multiple of the faster deck's.
    fade_stretch : float
        A paced fade lasts at most this multiple of its asked length (then the cap gives way).
    """

    def __init__(self, skeleton, clock: MasterClock, library=None, table=None, foot_lock: bool = True,
                 feet=None, contact_height: float | None = None, fade: str = "paced",
                 fade_speed_cap: float = 1.5, fade_stretch: float = 4.0, contact_speed: float | None = None):
        if fade not in ("paced", "linear"):
            raise InputError(f"fade must be 'paced' or 'linear', got {fade!r}")
        if not fade_speed_cap > 1.0:
            raise InputError(f"fade_speed_cap must exceed 1 (the decks' own speed), got {fade_speed_cap}")
        if not fade_stretch >= 1.0:
            raise InputError(f"fade_stretch must be at least 1 (the asked length), got {fade_stretch}")
        self.fade = fade
        self.fade_speed_cap = float(fade_speed_cap)
        self.fade_stretch = float(fade_stretch)
        self.parents = np.asarray(skeleton.parents)
        self._fk = _Kinematics(self.parents)
        self.offsets = np.asarray(skeleton.offsets, dtype=float)
        self.foot_lock = bool(foot_lock)
        self._legs = None
        if self.foot_lock:
            self.feet = list(feet) if feet is not None else foot_joints(
                skeleton.joint_names, (library.meta.get("feet") if library is not None else None))
            if contact_height is None:
                contact_height = floor_contact_height(library.clips if library is not None else [skeleton], self.feet)
            self.contact_height = float(contact_height)
            try:
                self._legs = [leg_chain(self.parents, f) for f in self.feet]
            except InputError:
                self._legs = None   # a foot without a leg above it: the root-shift lock alone
            if contact_speed is None and self._legs:
                _, _, k, f = self._legs[0][:4]
                leg = sum(np.linalg.norm(self.offsets[j]) for j in (k, f))
                contact_speed = 0.5 * leg
            self.contact_speed = float(contact_speed) if contact_speed is not None else np.inf
        # per clip, its feet's heights and planted frames [shape=(T, F) each], from its data
        self._contacts = {}
        # the feet held or eased by IK from a blend (see _hold_feet), or None; a foot let go
        # eases onto the blend over release_s seconds
        self._held = None
        self.release_s = 0.2
        self._lock_offset = np.zeros(3)
        self._lock_foot = None
        self._lock_prev = None
        # the blend's quaternions of the last frame, per deck, with the deck's epoch
        self._hemi = {"A": None, "B": None}
        # joints handed over to deck B: (the decks' epochs, mask [shape=(J,)], offsets [shape=(J, 4)])
        self._frozen = None
        self._cache = None
        #: local joint offsets [shape=(J, 3)] of the last pose (the rest offsets unless the
        #: library's joints translate: BVH position channels, blended like the root)
        self.translations = self.offsets
        self.clock = clock
        self.library = library
        self.table = table
        self.decks = {"A": Deck("A"), "B": Deck("B")}
        self.crossfader = 0.0
        self._ramp = None
        self._pace = self._pace_prev = self._pace_next = None
        #: a paced fade's mix trails its blend (:meth:`_follow`): the fade is not over yet
        self._lagging = False
        # a ``cue ... within`` waiting for the other deck's beat: {"deck", "from", "at", "beat", "fade"}
        self._pending = None
        self.t = 0.0
        self.w1, self.w2 = 0.5, 0.5
        self.last_root = None
        self._last_root_rot = None
        #: world joint positions [shape=(J, 3)] of the last pose, when they were computed
        self.last_positions = None
        #: the most recent applied actions (for inspection); bounded, since a live show applies
        #: about a thousand a second from a busy controller and the recorder keeps its own log
        self.log = collections.deque(maxlen=1024)

    # ---------------------------------------------------------------- control events
    def deck(self, name) -> Deck:
        if name not in self.decks:
            raise InputError(f"no deck {name!r}; decks are A and B")
        return self.decks[name]

    def load(self, deck: str, clip, beat: int = 0) -> None:
        if self.library is None:
            raise InputError("loading a clip by name needs a library")
        from .library import clip_index

        c = clip_index(self.library, clip)
        d = self.deck(deck)
        free = (self.library.meta.get("beat_fallback") or [None] * (c + 1))[c] == "free"
        d.load(self.library.clips[c], self.library.beat_times[c], beat, clip_index=c, free=free)
        if self.table is not None:
            d.set_loop(*self.best_loop(c))

    def best_loop(self, c: int, search_beats: int = 8) -> tuple[int, int]:
        """Loop beats of clip ``c``: the (end, start) pair with the lowest E_trans between the
        clip's last and first ``search_beats`` beats, so a looping deck wraps where the dance
        itself joins up best (a self-transition, as in Kovar's motion graphs)."""
        from .library import e_trans_block

        n = int(self.table.offsets[c + 1] - self.table.offsets[c])
        k = max(min(search_beats, n // 3), 1)
        ends = np.arange(n - k, n)
        e = e_trans_block(self.table, c, c, self.w1, self.w2, rows=ends)[:, :k]
        i, j = np.unravel_index(int(np.argmin(e)), e.shape)
        return int(ends[i]), int(j)

    def _wait_for_cut(self, deck: str, within: int) -> None:
        """CUE ``best`` that lets the other deck play on up to ``within`` beats for a better cut
        (:func:`library.best_transition`): the deck is cued when the other one reaches the
        chosen beat, and a timed crossfade asked meanwhile starts then."""
        from .library import best_transition

        other = "B" if deck == "A" else "A"
        a, me = self.decks[other], self.deck(deck)
        if self.table is None or a.clip_index is None or me.clip_index is None:
            raise InputError("cue 'best' needs a transition table and library clips on both decks")
        best = best_transition(self.table, a.clip_index, a.current_beat(), me.clip_index, within, self.w1, self.w2)
        if best["wait_beats"] == 0:
            me.cue(best["beat"])
            return
        self._pending = {"deck": deck, "from": other, "at": float(best["source_beat"]), "beat": best["beat"],
                         "fade": None}

    def _cut(self) -> None:
        """The waiting cue's moment (the other deck reached its beat): cue, place the deck on the
        mix as a CUE does, then start the crossfade that waited for it."""
        p, self._pending = self._pending, None
        self.decks[p["deck"]].cue(p["beat"])
        self._pace = None   # (the last frame's paced step is spent)
        self.pose()
        if p["fade"] is not None:
            self.apply(p["fade"])

    @property
    def waiting(self) -> bool:
        """A ``cue ... within`` waits for its cut."""
        return self._pending is not None

    def weight(self, name: str) -> float:
        """Crossfader weight of a deck (0 when it has no clip)."""
        a, b = self.decks["A"].clip is not None, self.decks["B"].clip is not None
        x = self.crossfader if (a and b) else (0.0 if a else 1.0)
        return 1.0 - x if name == "A" else x

    def best_cue(self, deck: str) -> int:
        """The best beat of ``deck``'s clip to enter at, from the other deck's next beat (CUE)."""
        from .library import candidates

        other = self.decks["B" if deck == "A" else "A"]
        me = self.deck(deck)
        if self.table is None or other.clip_index is None or me.clip_index is None:
            raise InputError("cue 'best' needs a transition table and library clips on both decks")
        ranked = candidates(self.table, other.clip_index, other.current_beat(), me.clip_index, 1, self.w1, self.w2)
        if not ranked:
            raise InputError(f"no transition candidate into {me.clip.name!r}")
        return ranked[0]["beat"]

    def apply(self, action: dict) -> None:
        """Apply one control event (see :data:`ACTIONS`), e.g. ``{"do": "play", "deck": "A"}``.

        Raises
        ------
        InputError
            Unknown action, missing or out-of-range argument, a deck without a clip.
        """
        act = action.get("do")
        deck = action.get("deck")
        val = action.get("value")
        if act not in ACTIONS:
            raise InputError(f"unknown mixer action {act!r}; actions: {', '.join(ACTIONS)}")
        if act == "load":
            if "clip" not in action:
                raise InputError("a load action needs a clip")
            self.load(deck, action["clip"], int(action.get("target", 0)))
        elif act in ("play", "pause", "toggle"):
            getattr(self.deck(deck), act)()
        elif act == "speed":
            self.deck(deck).set_speed(float(val))
        elif act == "sync":
            self.deck(deck).sync(True if val is None else bool(val))
        elif act == "scrub":
            self.deck(deck).scrub(float(val))
        elif act == "cue":
            beat = action.get("target", val)
            if beat is None:
                raise InputError("a cue action needs a target (a beat index or 'best')")
            within = int(action.get("within", 0))
            if within and beat != "best":
                raise InputError(f"a cue 'within' {within} beats needs target 'best', got {beat!r}")
            self._pending = None
            if within:
                self._wait_for_cut(deck, within)
            else:
                self.deck(deck).cue(self.best_cue(deck) if beat == "best" else int(beat))
        elif act == "crossfader":
            x = float(val)
            if not 0.0 <= x <= 1.0:
                raise InputError(f"crossfader must be in [0, 1], got {x}")
            over = float(action.get("over", 0.0))
            if self._pending is not None and over > 0:
                # a timed fade asked while a cue waits for its cut starts at the cut
                self._pending["fade"] = dict(action)
                self.log.append({"t": self.t, **action})
                return
            paced = bool(action.get("paced", self.fade == "paced")) and over > 0
            self._ramp = (self.t, self.crossfader, self.t + over, x, paced) if over > 0 else None
            self._pace_prev = self._pace_state() if paced else None
            self._lagging = self._lagging and paced
            if over <= 0:
                self.crossfader = x
        elif act == "weights":
            from .analysis import e_trans

            e_trans(0.0, 0.0, float(action["w1"]), float(action["w2"]))  # validates the range
            self.w1, self.w2 = float(action["w1"]), float(action["w2"])
        elif act == "master_bpm":
            self.clock.set_bpm(float(val), self.t)
        elif act == "master_phase":
            if "beat" not in action:
                raise InputError("a master_phase action needs a beat")
            self.clock.set_phase(float(action["beat"]), float(action.get("at", self.t)))
        self.log.append({"t": self.t, **action})

    # ---------------------------------------------------------------- time
    def tick(self, dt: float):
        """Advance by ``dt`` seconds and return the mixed pose.

        Returns
        -------
        root : np.ndarray [shape=(3,)]
        rotations : np.ndarray [shape=(J, 4)]
            Local rotations, root rotation first.
        """
        if self._pending is not None and \
                self.decks[self._pending["from"]].beat() >= self._pending["at"] - 1e-9:
            self._cut()
        # decks advance from the step's start: SYNC compares the playhead with the master
        # beat at the same instant, then both move by dt
        fading = self._ramp is not None or 0.0 < self.crossfader < 1.0
        for d in self.decks.values():
            d.hold_loop = fading
            d.advance(dt, self.t, self.clock)
        self.t += dt
        self._pace = None
        if self._ramp is not None:
            t0, x0, t1, x1, paced = self._ramp
            if not paced:
                a = min(max((self.t - t0) / (t1 - t0), 0.0), 1.0)
                self.crossfader = x0 + a * (x1 - x0)
                if a >= 1.0:
                    self._ramp = None
            else:
                # at most the asked rate; at least the rate that ends the fade by its longest
                rate = (x1 - x0) / (t1 - t0)
                x, left = self.crossfader, t0 + self.fade_stretch * (t1 - t0) - (self.t - dt)
                step = rate * dt
                # (the tolerances keep rounding from adding a last sliver of a frame)
                last = left <= dt * (1.0 + 1e-9)
                least = x1 - x if last else (x1 - x) * dt / left
                hi = x1 if abs(x1 - x) <= abs(step) * (1.0 + 1e-9) else x + step
                lo = x + least if abs(least) < abs(hi - x) else hi
                # the follower closes at least this part of its lag: it is gone by the deadline
                self._pace = (x, lo, hi, 1.0 if last else dt / left)
                self.crossfader = hi
        self._pace_next = None
        root, rot = self.pose()
        if self._ramp is not None and self._ramp[4]:
            if self.crossfader == self._ramp[3] and not self._lagging:
                self._ramp = self._pace_prev = None
            else:
                self._pace_prev = self._pace_next if self._pace_next is not None else self._pace_state()
        return root, rot

    @property
    def fading(self) -> bool:
        """A timed crossfade is under way."""
        return self._ramp is not None

    def _pace_state(self):
        """What a paced fade compares the next frame with: the mix's and each deck's joint
        positions now, and the decks' epochs (a jump breaks the comparison)."""
        decks = [self.decks["A"], self.decks["B"]]
        if any(d.clip is None for d in decks):
            return None
        mix = self.last_positions
        if mix is None and self._cache is not None:
            mix = self._fk.positions(self.translations, self._cache[0], self._cache[1])
        if mix is None:
            return None
        return (mix, [self._fk.positions(d.local_translations(), *d.world_pose()) for d in decks],
                [d.epoch for d in decks], (self._cache[0], self._cache[1], self.translations))

    def pose(self):
        """The mixed pose now (see :meth:`tick`), refitting silent decks' anchors."""
        live = [d for d in self.decks.values() if d.clip is not None]
        if not live:
            raise InputError("the mixer has no clip on either deck")
        if self.last_root is None:
            r, q = live[0].world_pose()
            self.last_root, self._last_root_rot = r, q[0]
        for d in live:
            if d.jumped and self.weight(d.name) > 0.0:
                # an audible deck that jumped (CUE) continues from where the mix was
                if self.last_positions is not None:
                    d.settle_onto(self.last_positions)
                else:
                    d.settle_at(self.last_root, self.last_heading)
        x = self.weight("B")
        pos = None
        pace = self._pace
        if pace is not None and (0.0 < pace[0] < 1.0 or 0.0 < pace[2] < 1.0):
            root, rot, pos = self._paced_blend(*pace)
        elif pace is not None and self._lagging:
            # the crossfader has arrived; the mix catches up with the deck it arrived at
            root, rot, pos = self._catch_up(pace[3])
        elif x <= 0.0 or x >= 1.0:
            solo = self.decks["A"] if x <= 0.0 else self.decks["B"]
            if np.any(self._lock_offset):
                # the blend ended: the foot-lock correction becomes part of the deck's anchor
                solo.shift_anchor(self._lock_offset)
                self._lock_offset = np.zeros(3)
            self._lock_foot = self._lock_prev = None
            self._hemi = {"A": None, "B": None}
            self._frozen = None
            root, rot = solo.world_pose()
            self.translations = solo.local_translations()
            if self._held is not None:
                # feet planted in the fade stay until the deck lifts them
                pos = self._fk.positions(self.translations, root, rot)
                rot, pos, self._held = self._hold_feet(x, rot, pos)
        else:
            decks = self._deck_poses()
            root, rot, self.translations, pos, lock = self._blend(x, *decks)
            if lock is not None:
                self._lock_offset, self._lock_foot, self._lock_prev, self._held = lock
        self.last_root, self._last_root_rot = root, rot[0]
        silent = [d for d in live if self.weight(d.name) <= 0.0]
        if silent and pos is None:
            pos = self._fk.positions(self.translations, root, rot)
        for d in silent:
            # silent decks follow the mix, placed where their whole pose best covers it
            # (heading and floor position), so they come in where the body is
            d.settle_onto(pos)
        self.last_positions = pos
        self._cache = (root, rot, pos)
        return root, rot

    @property
    def last_heading(self) -> float:
        """Heading (radians about +Y) of the last pose's root."""
        return 0.0 if self._last_root_rot is None else float(quat.yaw(self._last_root_rot))

    def _hemispheres(self, qa, qb):
        """Signs of both decks' quaternions continuous over the fade (no flips inside a fade).

        Shortest-arc SLERP of each frame on its own flips a joint by a full turn of its blend
        when the decks' rotations of it pass 180 degrees apart (15 of 18 speed spikes on real
        mocap). Here the arc is chosen once, the shorter one when the fade starts (or when a
        deck's playhead jumps), and each deck's quaternions then keep the sign closest to its
        previous frame's, so the blend moves continuously, the long way round if it must."""
        prev = {k: (v[1] if v is not None and v[0] == self.decks[k].epoch else None) for k, v in self._hemi.items()}
        if prev["A"] is not None:
            qa = _same_side(qa, prev["A"])
        qb = _same_side(qb, qa if prev["B"] is None else prev["B"])
        if prev["A"] is None and prev["B"] is not None:
            qa = _same_side(qa, qb)
        self._hemi = {"A": (self.decks["A"].epoch, qa), "B": (self.decks["B"].epoch, qb)}
        return qa, qb

    def _deck_poses(self):
        """Both decks' world poses and local translations, with the blend's hemispheres:
        ``(ra, qa, ta, rb, qb, tb)``."""
        ra, qa = self.decks["A"].world_pose()
        rb, qb = self.decks["B"].world_pose()
        qa, qb = self._hemispheres(qa, qb)
        if self.fade == "paced":
            self._freeze(qa, qb)
        return ra, qa, self.decks["A"].local_translations(), rb, qb, self.decks["B"].local_translations()

    def _freeze(self, qa, qb):
        """Hand a joint over to deck B with a fixed, fading offset once its decks turn 180
        degrees apart (their hemisphere-continuous quaternions' dot product goes negative).

        Following both decks the long way round from there on is continuous but unstable: as
        the two rotations come round to each other again the long arc nears a full turn about
        an axis that the decks' smallest moves swing (a CMU hand at dot -0.986 threw its thumb
        53 cm in one frame, the decks' fastest joint moving 9 cm). From the frame it crosses,
        the joint is ``slerp(o, 1, x) q_B`` with ``o = q_A q_B^-1`` of that frame, which equals
        the blend then and is inertialization (a fixed offset decaying with the crossfader)
        after. A deck's jump (CUE, wrap) starts over."""
        epochs = (self.decks["A"].epoch, self.decks["B"].epoch)
        fr = self._frozen
        if fr is None or fr[0] != epochs:
            fr = self._frozen = (epochs, np.zeros(len(qa), dtype=bool), quat.identity((len(qa),)))
        new = (np.vecdot(qa, qb) < 0.0) & ~fr[1]
        if new.any():
            fr[2][new] = quat.mul(qa[new], quat.conj(qb[new]))
            fr[1][new] = True

    def _blend(self, x, ra, qa, ta, rb, qb, tb):
        """The mix at crossfader ``x``, changing nothing: root, rotations, translations,
        joint positions (None without foot lock) and the foot lock's next state (or None)."""
        root = (1.0 - x) * ra + x * rb + self._lock_offset
        rot = slerp_along(qa, qb, x)
        fr = self._frozen
        if fr is not None and fr[1].any():
            m = fr[1]
            rot[m] = quat.mul(slerp_along(fr[2][m], quat.identity((int(m.sum()),)), x), qb[m])
        tr = (1.0 - x) * ta + x * tb
        if not self.foot_lock:
            return root, rot, tr, None, None
        root, rot, pos, lock = self._plant(x, root, rot, tr)
        return root, rot, tr, pos, lock

    def _paced_blend(self, x0, lo, hi, least):
        """The mix of a paced fade's frame: the crossfader moves from ``x0`` by as much of the
        step to ``hi`` as keeps every joint within the speed cap (:func:`fade_step`), and at
        least to ``lo``; where even that outruns the cap, the mix follows the blend at the
        cap's speed (:meth:`_follow`, closing at least ``least`` of the gap). Sets
        :attr:`crossfader` and the foot lock's state.

        The step is found on the straight line between the mix at ``x0`` and at ``hi``, then
        once more between ``x0`` and that first answer: a long step bends (a hand swinging
        through the gap moves on an arc), and the second pass brings it back within 1e-3 of
        its aim (0.999 of the cap) where the first overshot by 4 %."""
        decks = self._deck_poses()
        ra, qa, ta, rb, qb, tb = decks
        epochs = [self.decks["A"].epoch, self.decks["B"].epoch]
        pa, pb = self._fk.positions(ta, ra, qa), self._fk.positions(tb, rb, qb)
        limit = self._speed_limit(pa, pb, epochs)
        got = self._blend(hi, *decks)
        x = hi
        if limit is not None:  # else: nothing to compare with (after a jump)
            mix_prev = self._pace_prev[0]
            d0 = self._positions_of(self._blend(x0, *decks)) - mix_prev
            for _ in range(2):
                d1 = self._positions_of(got) - mix_prev
                if _max_step(d1, 0.0) <= limit:
                    break
                # aimed a little inside the cap: the second pass lands within 1e-3 of its aim
                x = x0 + fade_step(d0, d1, limit * 0.999) * (x - x0)
                if abs(x - x0) < abs(lo - x0):
                    x = lo
                got = self._blend(x, *decks)
        root, rot, tr, pos, lock = got
        if lock is not None:
            self._lock_offset, self._lock_foot, self._lock_prev, self._held = lock
        pos = self._positions_of(got)
        self.crossfader = float(x)
        root, rot, self.translations, pos = self._follow(root, rot, tr, pos, limit, least)
        self._pace_next = (pos, [pa, pb], epochs, (root, rot, self.translations))
        return root, rot, pos

    def _catch_up(self, least):
        """A paced fade's frame after the crossfader arrived while the mix still lags: deck B
        alone (its anchor with the foot lock's correction), followed at the speed cap."""
        solo = self.decks["B" if self.crossfader >= 1.0 else "A"]
        if np.any(self._lock_offset):
            solo.shift_anchor(self._lock_offset)
            self._lock_offset = np.zeros(3)
        self._lock_foot = self._lock_prev = None
        epochs = [self.decks["A"].epoch, self.decks["B"].epoch]
        pa, pb = (self._fk.positions(d.local_translations(), *d.world_pose()) for d in self.decks.values())
        root, rot = solo.world_pose()
        tr = solo.local_translations()
        pos = self._fk.positions(tr, root, rot)
        if self._held is not None:
            rot, pos, self._held = self._hold_feet(self.crossfader, rot, pos)
        root, rot, self.translations, pos = self._follow(root, rot, tr, pos, self._speed_limit(pa, pb, epochs), least)
        self._pace_next = (pos, [pa, pb], epochs, (root, rot, self.translations))
        return root, rot, pos

    def _speed_limit(self, pa, pb, epochs):
        """The longest joint move a paced fade allows this frame: ``fade_speed_cap`` times the
        faster deck's fastest joint since the last frame (``pa``, ``pb`` [shape=(J, 3)]: the
        decks' joint positions now); None after a deck's jump (nothing to compare with)."""
        prev = self._pace_prev
        if prev is None or prev[2] != epochs:
            return None
        return self.fade_speed_cap * max(_max_step(pa, prev[1][0]), _max_step(pb, prev[1][1]))

    def _follow(self, root, rot, tr, pos, limit, least):
        """The mix's pose this frame: the blend (``root``, ``rot``, ``tr``, ``pos``) where it is
        within ``limit`` of the last frame's mix, else the last mix moved toward it as far as
        the limit allows (each joint's rotation on its shorter arc, root and translations on a
        line, all by one fraction ``s``, at least ``least``). Sets :attr:`_lagging`.

        A blend at a crossfader that stands still can itself outrun both decks: per-joint
        blending of local rotations breaks the decks' cancelling twists (a CMU upper arm
        twisting 21 degrees a frame against its hand's 19) and moves a finger 4x faster than
        either deck moves anything. Following it at the cap bounds every frame by
        construction; the lag is taken up as soon as the blend moves slower than the cap, and
        the fade does not end before it is. ``s`` is found on the line between the last mix and
        the candidate (:func:`fade_step`), up to eight times: the joints move on arcs (four left a
        CMU knee at 1.505x the cap where a foot was being let go)."""
        if limit is None or _max_step(pos, self._pace_prev[0]) <= limit:
            self._lagging = False
            return root, rot, tr, pos
        mix_prev, _, _, (r0, q0, t0) = self._pace_prev
        q = _same_side(rot, q0)
        zero = np.zeros_like(pos)
        s = 1.0
        for _ in range(8):
            s = max(s * fade_step(zero, pos - mix_prev, limit * 0.995), least)
            cand = (r0 + s * (root - r0), slerp_along(q0, q, s), t0 + s * (tr - t0))
            pos = self._fk.positions(cand[2], cand[0], cand[1])
            if s <= least or _max_step(pos, mix_prev) <= limit:
                break
        self._lagging = s < 1.0
        return (*cand, pos)

    def _positions_of(self, blend) -> np.ndarray:
        """Joint positions of a :meth:`_blend` result (computed by the foot lock, or here)."""
        root, rot, tr, pos, _ = blend
        return pos if pos is not None else self._fk.positions(tr, root, rot)

    def _plant(self, x, root, rot, translations):
        """Keep the feet still during a crossfade at ``x``: the stance foot by shifting the
        root on the floor, every planted foot by leg IK (:meth:`_hold_feet`).

        Blending two dances moves the feet even where both dances plant them (their roots
        and legs disagree); the lower foot, while it is below the contact height, is held at
        its previous floor position and the root takes up the difference. Changes nothing:
        returns root, rotations, joint positions and the lock's next ``(offset, foot, foot
        position, held feet)``."""
        pos = self._fk.positions(translations, root, rot)
        h = pos[self.feet, 1]
        c = int(np.argmin(h))
        foot = self.feet[c]
        offset = self._lock_offset
        if h[c] >= self.contact_height:
            foot = None
        elif self._lock_foot == foot and self._lock_prev is not None:
            delta = self._lock_prev - pos[foot]
            delta[1] = 0.0
            root = root + delta
            pos = pos + delta
            offset = offset + delta
        # (the root-shift lock compares the blend's foot before the legs' IK with the last one's)
        at = None if foot is None else pos[foot].copy()
        held = None
        if self._legs:
            rot, pos, held = self._hold_feet(x, rot, pos)
        return root, rot, pos, (offset, foot, at, held)

    def _deck_contacts(self, deck):
        """A deck's feet now, from its clip's data: heights and planted [shape=(F,) each]."""
        clip = deck.clip
        if clip is None:
            return np.zeros(len(self.feet)), np.zeros(len(self.feet), dtype=bool)
        got = self._contacts.get(id(clip))
        if got is None or got[0] is not clip:
            got = self._contacts[id(clip)] = (clip, *foot_contacts(clip, self.feet, self.contact_height,
                                                                   self.contact_speed))
        i = min(max(int(round(deck.position * clip.fps)), 0), len(got[1]) - 1)
        return got[1][i], got[2][i]

    def _hold_feet(self, x, rot, pos):
        """Feet of the blend at crossfader ``x``: planted where the decks that plant them carry
        at least half the fader, held where they were planted and at the height those decks
        plant them, by leg IK (:func:`skeleton.reach_foot`); a free foot that the blend puts
        below the contact height raised to the height of the decks that swing it; a foot let
        go eased onto the blend over ``release_s``.

        Without this, a foot planted in one deck and swinging in the other moves at the swing's
        speed times the fader and stays low (blended with the planted one), so it skates; and
        the blend of two legs' angles reaches lower than either leg (a straight leg and one at
        angle t, averaged, reach ``L (cos(t/2) - (1 + cos t) / 2)`` further down: 2.6 cm for an
        80 cm leg at 30 degrees). A held foot stays held until the decks lift it off the floor
        (not when it only shuffles: let go low, its easing would skate), and a hold outlives
        the fade until the deck left playing lifts the foot (its own next step carries the foot
        to where that deck puts it). Returns the rotations and positions (copies where a leg
        moved) and the feet's state, None when nothing is held or eased: per foot ``(held,
        target, release offset, release start)``."""
        ha, ca = self._deck_contacts(self.decks["A"])
        hb, cb = self._deck_contacts(self.decks["B"])
        prev = self._held
        low = self.contact_height
        wa, wb = 1.0 - x, x
        state, moves = [], []
        for c, f in enumerate(self.feet):
            was = prev[c] if prev is not None else (False, None, None, -math.inf)
            pa, pb = bool(ca[c]), bool(cb[c])
            if was[0]:
                pa, pb = pa or ha[c] < low, pb or hb[c] < low
            # (a foot being let go is not caught again before its easing is over)
            held = wa * pa + wb * pb >= 0.5 and (was[0] or self.t - was[3] >= self.release_s)
            # the height of the decks that agree with the blend's contact (half the fader or more)
            ua, ub = wa * (pa == held), wb * (pb == held)
            if ua + ub <= 0.0:
                ua, ub = wa, wb   # (a foot being let go while both decks plant it)
            height = (ua * ha[c] + ub * hb[c]) / (ua + ub)
            p = pos[f]
            rel, since = was[2], was[3]
            if held:
                target = (was[1][0], height, was[1][2]) if was[0] else (p[0], height, p[2])
                since = -math.inf
            else:
                if was[0]:
                    rel, since = (was[1][0] - p[0], 0.0, was[1][2] - p[2]), self.t
                left = 1.0 - (self.t - since) / self.release_s
                if left > 0.0:
                    target = (p[0] + left * rel[0], max(p[1], height), p[2] + left * rel[2])
                else:
                    since = -math.inf
                    # a low free foot is lifted with the decks that swing it
                    target = (p[0], height, p[2]) if p[1] < min(height, low) else None
            if target is not None and max(abs(target[0] - p[0]), abs(target[1] - p[1]), abs(target[2] - p[2])) > 1e-3:
                moves.append((c, target))
            state.append((held, target, rel, since))
        if moves:
            free, rot, pos = pos, rot.copy(), pos.copy()
            for c, target in moves:
                if not reach_foot(rot, pos, self._legs[c], np.asarray(target)) and state[c][0]:
                    # out of the leg's reach the foot cannot stay (dragged, it would skate): it
                    # is let go from where the leg reached it and eases onto the blend
                    f = self.feet[c]
                    state[c] = (False, None, (pos[f, 0] - free[f, 0], 0.0, pos[f, 2] - free[f, 2]), self.t)
        if not any(st[0] or st[3] > -math.inf for st in state):
            return rot, pos, None
        # a held foot's target is where the leg reached it (out of reach, as near as it went)
        return rot, pos, [(h, tuple(pos[f].tolist()) if h else t, r, since)
                          for f, (h, t, r, since) in zip(self.feet, state)]

    def positions(self, root, rotations) -> np.ndarray:
        """World joint positions [shape=(J, 3)] of a pose (forward kinematics)."""
        if self._cache is not None and self._cache[0] is root and self._cache[1] is rotations \
                and self._cache[2] is not None:
            return self._cache[2]
        return self._fk.positions(self.translations, root, rotations)


def fade_step(d0: np.ndarray, d1: np.ndarray, limit: float) -> float:
    """How much of a crossfader step keeps every joint's move within ``limit``.

    Parameters
    ----------
    d0, d1 : np.ndarray [shape=(J, 3)]
        Each joint's move since the last frame if the crossfader stays (``d0``) or takes its
        whole step (``d1``); in between the move is taken as linear in the step (one frame's
        step is small enough for that).
    limit : float
        The longest move allowed (the speed cap times the faster deck's fastest joint).

    Returns
    -------
    s : float
        In [0, 1]: the largest part of the step with ``max_j |d0_j + s (d1_j - d0_j)| <= limit``;
        0 when a joint is past the limit already without it.

    Notes
    -----
    The blend adds ``w'(t) (p_B - p_A)`` to the joints' velocity; bounding the step bounds
    that term by construction. Per joint the condition is a quadratic in ``s`` whose larger
    root is where the joint reaches the limit.
    """
    e = d1 - d0
    a = np.vecdot(e, e)
    b = np.vecdot(d0, e)
    c = np.vecdot(d0, d0) - limit * limit
    if np.any(c > 0.0):
        return 0.0
    moving = a > 1e-18
    if not moving.any():
        return 1.0
    a, b, c = a[moving], b[moving], c[moving]
    root = (-b + np.sqrt(np.maximum(b * b - a * c, 0.0))) / a
    return float(min(1.0, max(0.0, root.min())))


def _max_step(p: np.ndarray, prev: np.ndarray) -> float:
    """The longest joint move [shape=(J, 3) each] between two frames."""
    d = p - prev
    return float(np.sqrt(np.vecdot(d, d).max()))


def _beat_at(t: float, b: list) -> float:
    """:func:`analysis.time_to_beat` of one time on a grid given as a list (the same arithmetic
    as its ``np.interp``, without building arrays: a mixer frame asks three times per deck)."""
    if t < b[0]:
        return (t - b[0]) / (b[1] - b[0])
    if t > b[-1]:
        return len(b) - 1 + (t - b[-1]) / (b[-1] - b[-2])
    j = bisect.bisect_right(b, t) - 1
    if j >= len(b) - 1:
        return float(len(b) - 1)
    return (1.0 / (b[j + 1] - b[j])) * (t - b[j]) + j


class _Kinematics:
    """Forward kinematics of one skeleton with buffers kept between frames (the mixer's FK).

    Composes the 4x4 joint transforms by pointer doubling: after step k each joint holds the
    product of its 2^k nearest ancestors' transforms and its own, so a skeleton of depth D
    takes ceil(log2(D + 1)) batched products (4 for the 100-joint CMU rig, depth 10) where
    :func:`skeleton.pose_positions` takes D, one per level. Same positions to rounding.
    """

    def __init__(self, parents):
        par = np.asarray(parents, dtype=int)
        J = len(par)
        self.J = J
        up = np.where(par < 0, J, par)           # index J: the identity above the roots
        up = np.append(up, J)
        self.steps = []
        while np.any(up[:J] != J):
            self.steps.append(up[:J].copy())
            up = up[up]
        self.m = np.zeros((J + 1, 4, 4))
        self.m[:, 3, 3] = 1.0
        self.m[J] = np.eye(4)
        # buffers reused every frame: the products ping-pong between m and spare
        self.spare = self.m.copy()
        self.gathered = np.empty((J, 4, 4))
        self.qq = np.empty((J, 4, 4))
        self.r9 = np.empty((J, 9))
        self.root = np.flatnonzero(par < 0)
        # (q q^T) flattened -> the 9 entries of the rotation matrix, for unit quaternions
        c = np.zeros((4, 4, 3, 3))
        w, x, y, z = range(4)
        for (i, j), (k, l), v in (((w, w), (0, 0), 1), ((x, x), (0, 0), 1), ((y, y), (0, 0), -1), ((z, z), (0, 0), -1),
                                  ((w, w), (1, 1), 1), ((x, x), (1, 1), -1), ((y, y), (1, 1), 1), ((z, z), (1, 1), -1),
                                  ((w, w), (2, 2), 1), ((x, x), (2, 2), -1), ((y, y), (2, 2), -1), ((z, z), (2, 2), 1),
                                  ((x, y), (0, 1), 2), ((w, z), (0, 1), -2), ((x, z), (0, 2), 2), ((w, y), (0, 2), 2),
                                  ((x, y), (1, 0), 2), ((w, z), (1, 0), 2), ((y, z), (1, 2), 2), ((w, x), (1, 2), -2),
                                  ((x, z), (2, 0), 2), ((w, y), (2, 0), -2), ((y, z), (2, 1), 2), ((w, x), (2, 1), 2)):
            c[i, j, k, l] += v
        self.c = c.reshape(16, 9)

    def positions(self, offsets, root_translation, rotations) -> np.ndarray:
        """World joint positions [shape=(J, 3)]; arguments as :func:`skeleton.pose_positions`."""
        J, m = self.J, self.m
        q = rotations
        np.multiply(q[:, :, None], q[:, None, :], out=self.qq)
        np.matmul(self.qq.reshape(J, 16), self.c, out=self.r9)
        m[:J, :3, :3] = self.r9.reshape(J, 3, 3)
        m[:J, :3, 3] = offsets
        m[self.root, :3, 3] = root_translation
        src, dst = m, self.spare
        for up in self.steps:
            src.take(up, axis=0, out=self.gathered)
            np.matmul(self.gathered, src[:J], out=dst[:J])
            src, dst = dst, src
        return src[:J, :3, 3].copy()


def _same_side(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``q`` [shape=(J, 4)] with each row's sign flipped where it lies opposite ``ref``'s."""
    return np.negative(q, out=q.copy(), where=np.vecdot(q, ref)[:, None] < 0.0)


def slerp_along(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """SLERP along the arc from ``a`` to ``b`` as signed [shape=(J, 4)], the longer one if
    their dot product is negative (:func:`quat.slerp` always takes the shorter: a blend kept
    continuous over time needs the arc it started on). Where the two are opposite (the same
    rotation, a full turn apart) there is no arc to follow and the shorter one is used."""
    d = np.clip(np.vecdot(a, b), -1.0, 1.0)
    theta = np.arccos(d)
    s = np.sin(theta)
    ok = s > 1e-6
    if ok.all():
        wa = np.sin((1.0 - t) * theta)
        wa /= s
        wb = np.sin(t * theta)
        wb /= s
    else:
        safe = np.where(ok, s, 1.0)
        wa = np.where(ok, np.sin((1.0 - t) * theta) / safe, 1.0 - t)
        wb = np.where(ok, np.sin(t * theta) / safe, t)
    q = wa[..., None] * a
    q += wb[..., None] * b
    bad = ~ok & (d < 0.0)
    if bad.any():
        q[bad] = quat.slerp(a[bad], b[bad], t)
    q /= np.sqrt(np.vecdot(q, q))[..., None]
    return q
