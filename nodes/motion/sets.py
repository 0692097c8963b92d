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

The MIDI recording is turned into actions by the live controller's mapping (the same file
`kagura live` uses; format in docs/live.md and :mod:`kagura.nodes.live.controller`).

Errors name the file and line of the offending action.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .mixer import ACTIONS, MasterClock, Mixer

__all__ = ["load_set", "midi_actions", "render_set", "yaml_with_lines"]



def yaml_with_lines(path: Path):
    """safe_load plus, for every mapping in a top-level `actions`/`controls` list, its line."""
    import yaml

    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None
    try:
        data = yaml.safe_load(text)
        root = yaml.compose(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark else str(path)
        raise InputError(f"{where}: not valid YAML ({getattr(e, 'problem', e)})") from None
    lines = {}
    if isinstance(root, __import__("yaml").MappingNode):
        for k, v in root.value:
            if isinstance(v, __import__("yaml").SequenceNode):
                lines[k.value] = [item.start_mark.line + 1 for item in v.value]
    return data, lines


def midi_actions(midi_path, mapping) -> list[dict]:
    """Mixer actions from a recorded MIDI file of controller events.

    The mapping and the file are read by the live mode's own readers
    (:func:`kagura.nodes.live.controller.read_mapping`, :class:`kagura.nodes.live.midi.FileSource`),
    so a recorded performance turns into exactly the actions the live controller applied.

    Parameters
    ----------
    midi_path : str or Path
    mapping : Mapping or str or Path
        A :class:`kagura.nodes.live.controller.Mapping`, or the mapping file to read.

    Returns
    -------
    actions : list of dict
        ``{"at": seconds, "do": ..., ..., "line": mapping line, "source": mapping file}`` in
        time order; messages no control matches are skipped.
    """
    from ..live.controller import Mapping, read_mapping
    from ..live.midi import FileSource

    if not isinstance(mapping, Mapping):
        mapping = read_mapping(mapping)
    out = []
    for t, msg in FileSource(midi_path).messages:
        for a in mapping.actions(msg):
            src, _, line = str(a.pop("source", "")).rpartition(":")
            out.append({"at": float(t), **a, "line": int(line) if line.isdigit() else None, "source": src})
    return out


def load_set(path) -> dict:
    """Read a set file (YAML, optionally with a MIDI recording; see module docs).

    Returns
    -------
    set : dict
        ``{"actions": [...], "fps": float or None, "duration": float or None, "path": str}``;
        each action keeps its ``line`` and ``source`` for error messages. MIDI actions are
        merged in time order with the YAML ones.
    """
    path = Path(path)
    data, lines = yaml_with_lines(path)
    if not isinstance(data, dict):
        raise InputError(f"{path}:1: a set file must be a mapping with an 'actions' list")
    unknown = sorted(set(data) - {"kagura_set", "fps", "duration", "actions", "midi", "name"})
    if unknown:
        raise InputError(f"{path}:1: unknown set keys {unknown}; known: kagura_set, name, fps, duration, actions, midi")
    acts = data.get("actions") or []
    if not isinstance(acts, list):
        raise InputError(f"{path}:1: 'actions' must be a list")
    out = []
    for k, a in enumerate(acts):
        line = lines.get("actions", [1] * (k + 1))[k]
        if not isinstance(a, dict):
            raise InputError(f"{path}:{line}: an action must be a mapping, got {a!r}")
        if ("beat" in a) == ("at" in a):
            raise InputError(f"{path}:{line}: an action needs exactly one time: 'beat' (master beats) or 'at' (seconds)")
        when = a.get("beat", a.get("at"))
        if not isinstance(when, (int, float)) or isinstance(when, bool) or not np.isfinite(when):
            raise InputError(f"{path}:{line}: action time must be a number, got {when!r}")
        if a.get("do") not in ACTIONS:
            raise InputError(f"{path}:{line}: unknown action {a.get('do')!r}; actions: {', '.join(ACTIONS)}")
        out.append({**a, "line": line, "source": str(path)})
    if data.get("midi"):
        m = data["midi"]
        if not isinstance(m, dict) or "file" not in m or "mapping" not in m:
            raise InputError(f"{path}: 'midi' needs 'file' and 'mapping'")
        base = path.parent
        out += midi_actions(base / m["file"], base / m["mapping"])
    for key in ("fps", "duration"):
        v = data.get(key)
        if v is not None and (not isinstance(v, (int, float)) or v <= 0):
            raise InputError(f"{path}: {key} must be a positive number, got {v!r}")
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
        ``root_translation`` [shape=(T, 3)], ``rotations`` [shape=(T, J, 4)], ``fps``,
        ``crossfader`` [shape=(T,)], ``deck_clips`` [shape=(T, 2)] (clip index per deck, -1
        when empty), ``deck_beats`` [shape=(T, 2)], ``events`` (the applied actions with
        their times), ``music``.
    """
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
        xf[f] = mixer.crossfader
        for c, name in enumerate("AB"):
            d = mixer.decks[name]
            if d.clip is not None:
                deck_clips[f, c] = -1 if d.clip_index is None else d.clip_index
                deck_beats[f, c] = d.beat()
        if on_progress and f % 600 == 0:
            on_progress(f)
    return {"root_translation": root, "rotations": rot, "fps": fps, "crossfader": xf,
            "deck_clips": deck_clips, "deck_beats": deck_beats, "events": events,
            "music": music or {"bpm": clock.bpm, "beat_times": [], "downbeat_times": []}}
