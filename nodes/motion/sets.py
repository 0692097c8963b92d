"""Offline DanceDJ sets: a timed list of mixer actions (YAML, or MIDI + a mapping) rendered
to a dance.

A YAML set::

    kagura_set: 1
    fps: 60                    # output frame rate (default: the library's)
    duration: 40.0             # seconds (default: the music's length, else the last action + 4 beats)
    actions:                   # time: `beat` (master beats from the music's first beat) or `at` (seconds)
      - {beat: 0, do: load, deck: A, clip: bounce}
      - {beat: 0, do: play, deck: A}
      - {beat: 0, do: sync, deck: A}
      - {beat: 14, do: load, deck: B, clip: wave}
      - {beat: 16, do: cue, deck: B, target: best}
      - {beat: 16, do: play, deck: B}
      - {beat: 16, do: sync, deck: B}
      - {beat: 16, do: crossfader, value: 1.0, over_beats: 2}
    midi:                      # optional: controller events recorded in a MIDI file
      file: performance.mid
      mapping: controller.yaml

A MIDI recording is turned into actions by the live controller's mapping, which lives in the
live domain, above this one: :func:`kagura.nodes.live.sets.load_set` reads such a set (node
``live.offline_set``) and hands this module's :func:`load_set` its reader.

Errors name the file and line of the offending action.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from kagura.runner.errors import InputError
from kagura.runner.yamlines import read_yaml
from .mixer import MasterClock, Mixer, check_action

__all__ = ["load_set", "render_set", "render_set_clip", "inline_set", "check_clips", "SET_KEYS"]


def load_set(path, read_midi=None) -> dict:
    """Read a set file (YAML, optionally with a MIDI recording; see module docs).

    Parameters
    ----------
    path : str or Path
    read_midi : callable(midi_path, mapping_path) -> list of dict, or None
        Turns a ``midi:`` recording into actions (:func:`kagura.nodes.live.sets.midi_actions`);
        without it a set with a ``midi:`` key is refused with a pointer to ``live.offline_set``.

    Returns
    -------
    set : dict
        ``{"actions": [...], "fps": float or None, "duration": float or None, "path": str}``;
        each action keeps its ``line`` and ``source`` for error messages. MIDI actions are
        merged in time order with the YAML ones.
    """
    path = Path(path)
    doc = read_yaml(path, what="set file")
    data = doc.data
    if not isinstance(data, dict):
        raise InputError(f"{path}:1: a set file must be a mapping with an 'actions' list")
    unknown = sorted(set(data) - {"kagura_set", "fps", "duration", "actions", "midi", "name"})
    if unknown:
        raise InputError(f"{doc.where(unknown[0])}: unknown set keys {unknown}; known: kagura_set, name, fps, duration, actions, midi")
    acts = data.get("actions") or []
    if not isinstance(acts, list):
        raise InputError(f"{doc.where('actions')}: 'actions' must be a list")
    out = []
    for k, a in enumerate(acts):
        line = doc.line("actions", k)
        if not isinstance(a, dict):
            raise InputError(f"{path}:{line}: an action must be a mapping, got {a!r}")
        if ("beat" in a) == ("at" in a):
            raise InputError(f"{path}:{line}: an action needs exactly one time: 'beat' (master beats) or 'at' (seconds)")
        when = a.get("beat", a.get("at"))
        if not isinstance(when, (int, float)) or isinstance(when, bool) or not np.isfinite(when):
            raise InputError(f"{path}:{line}: action time must be a number, got {when!r}")
        _check(a, f"{path}:{line}")
        if isinstance(a.get("clip"), int) and not isinstance(a["clip"], bool):
            _check_clip_index(a["clip"], doc, path, ("actions", k, "clip"))
        out.append({**a, "line": line, "source": str(path)})
    if data.get("midi"):
        m = data["midi"]
        if not isinstance(m, dict) or "file" not in m or "mapping" not in m:
            raise InputError(f"{doc.where('midi')}: 'midi' needs 'file' and 'mapping'")
        if read_midi is None:
            raise InputError(f"{path}: this set has a MIDI recording ('midi'); render it with live.offline_set, "
                             "which reads MIDI through the live controller's mapping")
        base = path.parent
        out += read_midi(base / m["file"], base / m["mapping"])
    for key in ("fps", "duration"):
        v = data.get(key)
        if v is not None and (not isinstance(v, (int, float)) or v <= 0):
            raise InputError(f"{doc.where(key)}: {key} must be a positive number, got {v!r}")
    return {"actions": out, "fps": data.get("fps"), "duration": data.get("duration"), "path": str(path),
            "name": data.get("name", path.stem)}


def render_set(set_spec: dict, library, table=None, music: dict | None = None, fps: float | None = None,
               duration: float | None = None, on_progress=None) -> dict:
    """Drive the mixer through a set and record the audience's dance.

    Parameters
    ----------
    set_spec : dict
        From :func:`load_set` (or built in code: ``{"actions": [...]}``).
    library : MotionLibrary-like
    table : TransitionTable-like or None
        Needed by ``cue ... target: best``.
    music : dict or None
        The set's music: ``{"bpm", "beat_times", "downbeat_times", "duration", "source"}``;
        the master clock follows its beat grid. Without music the master tempo is the first
        clip's and the grid starts at 0 s.
    fps, duration : float or None
        Override the set's values.
    on_progress : callable(int) or None

    Returns
    -------
    result : dict
        ``root_translation`` [shape=(T, 3)], ``rotations`` [shape=(T, J, 4)], ``translations``
        [shape=(T, J, 3)] (None unless the library's joints translate), ``fps``,
        ``crossfader`` [shape=(T,)], ``deck_clips`` [shape=(T, 2)] (clip index per deck, -1
        when empty), ``deck_beats`` [shape=(T, 2)], ``events`` (the applied actions with
        their times), ``music``.
    """
    check_clips(set_spec, library)
    fps = float(fps or set_spec.get("fps") or library.meta["fps"])
    if music is not None:
        beats = np.asarray(music["beat_times"], dtype=float)
        clock = MasterClock(float(music["bpm"]), beats)
    else:
        bpm = float(library.bpm[0])
        beats = None
        clock = MasterClock(bpm)
    src = set_spec.get("path", "set")

    def when(a):
        if "at" in a:
            return float(a["at"])
        b = float(a["beat"])
        if beats is None:
            return b * 60.0 / clock.bpm
        # beat b of the master grid (extrapolated past its ends at the end tempi)
        k = np.arange(len(beats))
        if b <= k[-1]:
            return float(np.interp(b, k, beats)) if b >= 0 else float(beats[0] + b * (beats[1] - beats[0]))
        return float(beats[-1] + (b - k[-1]) * (beats[-1] - beats[-2]))

    acts = []
    for a in set_spec["actions"]:
        a = dict(a)
        t = when(a)
        if "over_beats" in a:
            a["over"] = float(a.pop("over_beats")) * 60.0 / clock.bpm
        acts.append((t, a))
    acts.sort(key=lambda x: x[0])
    if duration is None:
        duration = set_spec.get("duration") or (music or {}).get("duration")
    if duration is None:
        duration = (acts[-1][0] if acts else 0.0) + 4 * 60.0 / clock.bpm
    T = int(np.floor(float(duration) * fps)) + 1
    mixer = Mixer(library.clips[0], clock, library, table)
    J = len(library.clips[0].joint_names)
    root = np.empty((T, 3))
    rot = np.empty((T, J, 4))
    moving = any(getattr(c, "translations", None) is not None for c in library.clips)
    tr = np.empty((T, J, 3)) if moving else None
    xf = np.empty(T)
    deck_clips = np.full((T, 2), -1, dtype=np.int64)
    deck_beats = np.zeros((T, 2))
    events = []
    # Frames before the first load show that clip's first pose: the first load is applied at
    # frame 0 (a paused deck is a still pose, so loading early changes nothing else).
    first_load = next((i for i, (_, a) in enumerate(acts) if a.get("do") == "load"), None)
    if first_load is None:
        raise InputError(f"{src}: the set never loads a clip (add a 'load' action)")
    acts.insert(0, (0.0, acts.pop(first_load)[1]))
    k = 0
    dt = 1.0 / fps
    for f in range(T):
        t = f * dt
        while k < len(acts) and acts[k][0] <= t + 1e-9:
            ta, a = acts[k]
            args = {x: v for x, v in a.items() if x not in ("beat", "at", "line", "source")}
            try:
                mixer.apply(args)
            except InputError as e:
                raise InputError(f"{a.get('source', src)}:{a.get('line', '?')}: action {a.get('do')!r} at "
                                 f"{ta:.3f} s (frame {f}): {e}") from None
            events.append({"t": ta, "frame": f, **args})
            k += 1
        if f == 0:
            r, q = mixer.pose()
        else:
            r, q = mixer.tick(dt)
        root[f], rot[f] = r, q
        if tr is not None:
            tr[f] = mixer.translations
        xf[f] = mixer.crossfader
        for c, name in enumerate("AB"):
            d = mixer.decks[name]
            if d.clip is not None:
                deck_clips[f, c] = -1 if d.clip_index is None else d.clip_index
                deck_beats[f, c] = d.beat()
        if on_progress and f % 600 == 0:
            on_progress(f)
    return {"root_translation": root, "rotations": rot, "translations": tr, "fps": fps, "crossfader": xf,
            "deck_clips": deck_clips, "deck_beats": deck_beats, "events": events,
            "music": music or {"bpm": clock.bpm, "beat_times": [], "downbeat_times": []}}


def render_set_clip(set_spec: dict, library, table=None, music: dict | None = None, *, fps: float | None = None,
                    duration: float | None = None, name: str = "mix"):
    """:func:`render_set` as a MotionClip on the library's skeleton, the set's timeline in its meta.

    Returns
    -------
    MotionClip
        ``meta["set"]`` holds the applied events, the crossfader and the decks' clips and beats
        per frame; ``meta["music"]`` the music the set followed.
    """
    from kagura.nodes.core.types import MotionClip

    r = render_set(set_spec, library, table, music, fps=fps, duration=duration)
    skel = library.clips[0]
    meta = {"music": r["music"], "set": {"events": _jsonable(r["events"]), "crossfader": r["crossfader"],
                                        "deck_clips": r["deck_clips"], "deck_beats": r["deck_beats"]},
            "end_sites": (skel.meta or {}).get("end_sites", {})}
    if "channels" in (skel.meta or {}):
        meta["channels"] = skel.meta["channels"]
    return MotionClip(name=name, joint_names=list(skel.joint_names), parents=np.asarray(skel.parents),
                      offsets=np.asarray(skel.offsets), root_translation=r["root_translation"],
                      rotations=r["rotations"], fps=r["fps"], meta=meta, translations=r["translations"])


def inline_set(actions: list) -> dict:
    """A set from actions given inline (a node parameter): each action's line is its position.

    Raises
    ------
    InputError
        ``actions param, action k: ...`` for an action :func:`check_action` refuses or one
        without exactly one time (``beat`` or ``at``).
    """
    for k, a in enumerate(actions):
        where = f"actions param, action {k + 1}"
        if not isinstance(a, dict):
            raise InputError(f"{where}: an action must be a mapping, got {a!r}")
        if ("beat" in a) == ("at" in a):
            raise InputError(f"{where}: an action needs exactly one time: 'beat' (master beats) or 'at' (seconds)")
        _check(a, where)
    return {"actions": [dict(a, line=k + 1, source="actions param") for k, a in enumerate(actions)],
            "path": "actions param"}


#: keys of a set's action that the set itself consumes (its time and a ramp in beats)
SET_KEYS = ("beat", "at", "over_beats")


def _check(action: dict, where: str) -> None:
    try:
        check_action(action, SET_KEYS)
    except InputError as e:
        raise InputError(f"{where}: {e}") from None


def _check_clip_index(value: int, doc, path, key_path) -> None:
    """A clip given as a number is an index only when written as one: YAML reads ``005_12`` as
    the octal 330 and ``1:30`` as 90, which are names the user meant, not indices."""
    import re

    line = doc.line(*key_path)
    text = Path(path).read_text(encoding="utf-8", errors="replace").splitlines()[line - 1] if line else ""
    m = re.search(r"\bclip\s*:\s*([^,}\s#]+)", text)
    written = m.group(1) if m else str(value)
    if written != str(value):
        raise InputError(f"{path}:{line}: clip {written} is read by YAML as the number {value}, not the name "
                         f"{written!r}: quote clip names ('{written}'); a clip index is written as a plain number")


def check_clips(set_spec: dict, library) -> None:
    """Every ``load`` of a set names a clip of the library (checked before the first frame).

    Raises
    ------
    InputError
        ``file:line: ...`` naming the clip and the library's clips.
    """
    from .library import clip_index

    for a in set_spec["actions"]:
        if a.get("do") == "load":
            try:
                clip_index(library, a["clip"])
            except InputError as e:
                raise InputError(f"{a.get('source', set_spec.get('path', 'set'))}:{a.get('line', '?')}: {e}") from None


def _jsonable(events):
    return [{k: (v if isinstance(v, (str, int, float, bool)) or v is None else str(v)) for k, v in e.items()}
            for e in events]
