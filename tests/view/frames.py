"""Live DanceDJ frames built from the real engine, as the live mixer node sends them.

The demo library (kagura.nodes.motion.demo), its transition table and a
kagura.nodes.motion.mixer.Mixer driven by Mixer.apply actions and Mixer.tick: the frame
dict has the schema of docs/live_view.md. The demo skeleton is in centimetres; frames are in
metres, as the contract says.
"""
from __future__ import annotations

import numpy as np

from kagura.runner.errors import InputError

__all__ = ["DemoSet", "demo_engine", "timeline_costs"]

_ENGINE = {}


def demo_engine():
    """(library, table) of the six demo dances, built once per process (about 2 s)."""
    if not _ENGINE:
        from kagura.nodes.motion.demo import demo_library
        from kagura.nodes.motion.library import build_library, transition_table
        from kagura.nodes.motion.types import MotionLibrary, TransitionTable
        from kagura.nodes.core.types import MotionClip

        lib = MotionLibrary(**build_library([MotionClip(**d) for d in demo_library()], name="demo"))
        _ENGINE["v"] = (lib, TransitionTable(**transition_table(lib)))
    return _ENGINE["v"]


def timeline_costs(mixer, deck: str):
    """Per beat of ``deck``'s clip, E_trans (eq. 5.1) of cutting from the other deck's next
    beat to that beat, min-max normalised to 0..1; None when either deck is empty."""
    from kagura.nodes.motion.library import e_trans_block

    me, other = mixer.decks[deck], mixer.decks["B" if deck == "A" else "A"]
    if me.clip_index is None or other.clip_index is None:
        return None
    e = e_trans_block(mixer.table, other.clip_index, me.clip_index, mixer.w1, mixer.w2,
                      rows=np.array([other.current_beat()]))[0]
    span = float(e.max() - e.min())
    return ((e - e.min()) / span if span > 0 else np.zeros_like(e)).tolist()


class DemoSet:
    """A little DJ set on the demo library: deck A plays, B is cued to the best beat, the
    crossfader moves; :meth:`frame` gives one live frame per call.

    Parameters
    ----------
    fps : float
    actions : dict or None
        ``{frame index: [action dicts]}`` applied before that frame's tick (default: a set
        that loads both decks, syncs them and fades A -> B over 2 s from frame 60).
    """

    UNIT = 0.01  # the demo skeleton is in centimetres

    def __init__(self, fps: float = 60.0, actions=None, bpm: float = 120.0):
        from kagura.nodes.motion.mixer import MasterClock, Mixer

        self.lib, self.table = demo_engine()
        self.fps = float(fps)
        self.mixer = Mixer(self.lib.clips[0], MasterClock(bpm), self.lib, self.table)
        self.joints = list(self.lib.clips[0].joint_names)
        self.parents = [int(p) for p in self.lib.clips[0].parents]
        self.actions = actions if actions is not None else {
            0: [{"do": "load", "deck": "A", "clip": "bounce"}, {"do": "play", "deck": "A"},
                {"do": "sync", "deck": "A"}, {"do": "load", "deck": "B", "clip": "wave"}],
            30: [{"do": "cue", "deck": "B", "target": "best"}, {"do": "play", "deck": "B"},
                 {"do": "sync", "deck": "B"}],
            60: [{"do": "crossfader", "value": 1.0, "over": 2.0}],
        }
        self.i = 0
        self._timelines = {"A": (None, None), "B": (None, None)}

    def _timeline(self, deck):
        # recomputed when the other deck's next beat or either clip changes, as a live node would
        other = self.mixer.decks["B" if deck == "A" else "A"]
        key = (self.mixer.decks[deck].clip_index, other.clip_index, other.current_beat() if other.clip else None)
        if self._timelines[deck][0] != key:
            self._timelines[deck] = (key, timeline_costs(self.mixer, deck))
        return self._timelines[deck][1]

    def frame(self) -> dict:
        """Apply this frame's actions, tick the mixer by 1/fps, return the frame dict."""
        from kagura.nodes.motion.skeleton import pose_positions

        m = self.mixer
        applied, errors = [], []
        for a in self.actions.get(self.i, []):
            try:
                m.apply(a)
                applied.append(a)
            except InputError as e:
                errors.append(f"{a.get('do')} {a.get('deck', '')}: {e}".replace("  ", " "))
        root, rot = m.tick(1.0 / self.fps)
        mix = m.positions(root, rot) * self.UNIT
        decks = {}
        for name, d in m.decks.items():
            if d.clip is None:
                decks[name] = {"positions": None, "clip": None, "title": "", "duration_s": 0.0, "bpm": 0.0,
                               "beat": 0.0, "n_beats": 0, "playing": False, "synced": False, "speed": d.speed,
                               "weight": m.weight(name), "timeline": None}
                continue
            r, q = d.world_pose()
            decks[name] = {"positions": pose_positions(m.parents, m.offsets, r, q) * self.UNIT,
                           "clip": d.clip.name, "title": f"{d.clip.name} (kagura demo)",
                           "duration_s": float(d.duration), "bpm": float(self.lib.bpm[d.clip_index]),
                           "beat": d.beat(), "n_beats": int(len(d.beats)), "playing": d.playing,
                           "synced": d.synced, "speed": d.speed, "weight": m.weight(name),
                           "timeline": self._timeline(name)}
        best = {}
        for name in "AB":
            try:
                best[name] = m.best_cue(name)
            except InputError:
                best[name] = None
        f = {"t": self.i / self.fps, "fps": self.fps, "joints": self.joints, "parents": self.parents, "mix": mix,
             "decks": decks, "crossfader": m.crossfader,
             "master": {"bpm": m.clock.bpm, "beat": m.clock.beat(m.t)},
             "best_cue": best, "actions": applied, "errors": errors}
        self.i += 1
        return f
