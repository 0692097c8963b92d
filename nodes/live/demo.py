"""A scripted DJ performance, played on a controller mapping and recorded as a MIDI file.

The demo of ``graphs/dance_live.yaml`` needs a performer; this module is one. A script is a
list of gestures on the master beat grid (PLAY, SYNC, a pad that loads a dance, CUE best,
a crossfader sweep, a jog nudge, a tempo-fader move); :func:`perform` finds the control each
gesture needs in the mapping and emits the MIDI messages a real controller would send
(note on/off for buttons, a stream of cc values at 30 Hz for a fader move, relative ticks
for a jog wheel). Played back through ``live.midi_in`` + ``live.controller`` it drives the
mixer like a person at the controller, so the whole live path (file source, mapping, mixer,
recorder) runs on a fresh clone with no hardware.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from kagura.runner.errors import InputError
from .controller import Mapping, unit_to_raw

__all__ = ["DEMO_SCRIPT", "perform", "write_midi"]

#: (master beat, gesture, arguments). Gestures: press (a button of an action), fader (move a
#: fader from its current value to `to` over `beats`), jog (relative ticks).
DEMO_SCRIPT = [
    (0.0, "press", {"action": "toggle", "deck": "A"}),
    (0.0, "press", {"action": "sync", "deck": "A"}),
    (10.0, "press", {"action": "load", "deck": "B", "clip": 2}),
    (16.0, "press", {"action": "cue", "deck": "B"}),
    (16.0, "press", {"action": "toggle", "deck": "B"}),
    (16.0, "press", {"action": "sync", "deck": "B"}),
    (16.0, "fader", {"action": "crossfader", "to": 1.0, "beats": 2}),
    (26.0, "press", {"action": "load", "deck": "A", "clip": 5}),
    (32.0, "press", {"action": "cue", "deck": "A"}),
    (32.0, "press", {"action": "toggle", "deck": "A"}),
    (32.0, "fader", {"action": "crossfader", "to": 0.0, "beats": 2}),
    (40.0, "jog", {"deck": "A", "ticks": 3}),
    (42.0, "fader", {"action": "weights", "to": 0.8, "beats": 1}),
    (44.0, "press", {"action": "load", "deck": "B", "clip": 4}),
    (48.0, "press", {"action": "cue", "deck": "B"}),
    (48.0, "press", {"action": "toggle", "deck": "B"}),
    (48.0, "fader", {"action": "crossfader", "to": 0.5, "beats": 4}),
    (60.0, "fader", {"action": "crossfader", "to": 1.0, "beats": 2}),
    (64.0, "press", {"action": "load", "deck": "A", "clip": 3}),
    (68.0, "press", {"action": "cue", "deck": "A"}),
    (68.0, "press", {"action": "toggle", "deck": "A"}),
    (68.0, "press", {"action": "sync", "deck": "A"}),  # SYNC off: the tempo fader takes over
    (68.0, "fader", {"action": "speed", "deck": "A", "to": 1.04, "beats": 2}),
    (68.0, "fader", {"action": "crossfader", "to": 0.0, "beats": 1}),
]


def _find(mapping: Mapping, action: str, deck=None, kind=None, **match):
    for c in mapping.controls:
        if c.action != action or (deck is not None and c.args.get("deck") != deck):
            continue
        if kind is not None and c.kind != kind:
            continue
        if any(c.args.get(k) != v for k, v in match.items()):
            continue
        return c
    what = " ".join([action] + ([f"deck {deck}"] if deck else []) + [f"{k} {v}" for k, v in match.items()])
    raise InputError(f"{mapping.path}: the demo performance needs a control for {what}, and the mapping has none")


def perform(mapping: Mapping, script=None, bpm: float = 120.0, lead_in_s: float = 0.5, rate_hz: float = 30.0,
            until_beat: float | None = None) -> list:
    """Turn a gesture script into timed MIDI messages on ``mapping``'s controls.

    Parameters
    ----------
    mapping : Mapping
    script : list of (beat, gesture, dict) or None
        :data:`DEMO_SCRIPT` by default.
    bpm, lead_in_s : float
        The master grid: beat b is at ``lead_in_s + b * 60 / bpm`` seconds (as
        ``motion.demo_music`` makes it).
    rate_hz : float
        cc messages per second during a fader move.
    until_beat : float or None
        Drop gestures from this beat on (a shorter performance).

    Returns
    -------
    messages : list of (float, mido.Message)
        In time order.
    """
    import mido

    spb = 60.0 / bpm
    out = []
    faders: dict = {}  # control -> unit position (faders start at 0, as a reset controller)
    for beat, gesture, a in script or DEMO_SCRIPT:
        if until_beat is not None and beat >= until_beat:
            continue
        t = lead_in_s + beat * spb
        if gesture == "press":
            match = {k: v for k, v in a.items() if k in ("clip",)}
            c = _find(mapping, a["action"], a.get("deck"), **match)
            ch = c.channel or 0
            if c.kind == "note":
                out.append((t, mido.Message("note_on", note=c.number, velocity=127, channel=ch)))
                out.append((t + 0.08, mido.Message("note_off", note=c.number, velocity=0, channel=ch)))
            else:
                out.append((t, mido.Message("control_change", control=c.number, value=127, channel=ch)))
                out.append((t + 0.08, mido.Message("control_change", control=c.number, value=0, channel=ch)))
        elif gesture == "fader":
            c = _find(mapping, a["action"], a.get("deck"))
            if c.kind not in ("cc", "pitchwheel") or c.range is None:
                raise InputError(f"{mapping.path}:{c.line}: the demo moves {a['action']} as a fader; this control is not one")
            lo, hi = c.range
            x1 = (float(a["to"]) - lo) / (hi - lo)
            x1 = 1.0 - x1 if c.invert else x1
            x0 = faders.get(id(c), 0.5 if a["action"] in ("speed", "weights") else 0.0)
            n = max(int(round(a["beats"] * spb * rate_hz)), 1)
            last = None
            for k in range(1, n + 1):
                raw = unit_to_raw(c.kind, x0 + (x1 - x0) * k / n)
                if raw == last:
                    continue
                last = raw
                tk = t + (k - 1) / rate_hz
                ch = c.channel or 0
                msg = (mido.Message("control_change", control=c.number, value=int(np.clip(raw, 0, 127)), channel=ch)
                       if c.kind == "cc" else mido.Message("pitchwheel", pitch=int(np.clip(raw, -8192, 8191)), channel=ch))
                out.append((tk, msg))
            faders[id(c)] = x1
        elif gesture == "jog":
            c = _find(mapping, "scrub", a["deck"], kind="cc")
            ticks = int(a["ticks"])
            one = 65 if ticks > 0 else 63
            if c.relative == "twos_complement":
                one = 1 if ticks > 0 else 127
            for k in range(abs(ticks)):
                out.append((t + k / rate_hz,
                            mido.Message("control_change", control=c.number, value=one, channel=c.channel or 0)))
        else:
            raise InputError(f"unknown gesture {gesture!r} in the performance script (press, fader, jog)")
    out.sort(key=lambda m: m[0])
    return out


def write_midi(path, messages, bpm: float = 120.0, ticks_per_beat: int = 960) -> Path:
    """Write timed messages as a type-0 MIDI file at a constant tempo.

    Times are quantised to ticks (about 0.5 ms at 120 BPM and 960 ticks per beat); the
    file source delivers them at the quantised times, which is what the live run sees.
    """
    import mido

    mid = mido.MidiFile(type=0, ticks_per_beat=ticks_per_beat)
    track = mido.MidiTrack()
    mid.tracks.append(track)
    tempo = mido.bpm2tempo(bpm)
    track.append(mido.MetaMessage("set_tempo", tempo=tempo, time=0))
    prev = 0
    for t, msg in messages:
        tick = int(round(mido.second2tick(t, ticks_per_beat, tempo)))
        track.append(msg.copy(time=tick - prev))
        prev = tick
    track.append(mido.MetaMessage("end_of_track", time=0))
    path = Path(path)
    mid.save(str(path))
    return path
