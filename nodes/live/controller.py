"""Controller mappings: MIDI messages from a DJ controller -> DanceDJ mixer actions (seed
table 5.1, section 5.3).

A mapping is a YAML file with a ``controls`` list; each entry binds one control to one
action of :data:`kagura.nodes.motion.mixer.ACTIONS` (the dicts ``Mixer.apply`` takes)::

    kagura_mapping: 1
    name: my controller
    controls:
      - {cc: 31, channel: 6, action: crossfader}                 # 0..127 -> 0..1
      - {cc: 0, channel: 0, action: speed, deck: A, range: [0.92, 1.08], invert: true}
      - {cc: 33, channel: 0, action: scrub, deck: A, relative: offset64, step: 1.0}
      - {note: 11, channel: 0, action: toggle, deck: A}           # PLAY/PAUSE
      - {note: 12, channel: 1, action: cue, deck: B, target: best}
      - {note: 88, channel: 0, action: sync, deck: A, toggle: true}
      - {cc: 23, channel: 6, action: weights}                    # pinch fader: w1 = 1 - x, w2 = x
      - {note: 0, channel: 7, action: load, deck: A, clip: 0}     # a pad loads library clip 0

Bindings
    ``cc: N`` (control change), ``note: N`` (note on with velocity > 0; note off is ignored)
    or ``pitchwheel: true`` (14-bit); ``channel`` 0..15 (0-based, as mido counts; omitted:
    any channel). The spelling of kagura's set files (``type: control_change, control: N``,
    ``type: note_on, note: N``, ``do:`` for ``action:``) is read too.
Values
    A fader or knob (cc, pitchwheel) on a value action (crossfader, speed, master_bpm,
    weights) is scaled from 0..127 (pitchwheel -8192..8191; the centre detent 64, resp. 0,
    is exactly the middle) onto ``range`` (crossfader and
    weights default [0, 1]; speed and master_bpm need one); ``invert: true`` flips it.
    ``relative`` (only scrub) reads an endless encoder: ``offset64`` (64 = no move, 65 = +1,
    63 = -1; ``true`` means this) or ``twos_complement`` (1 = +1, 127 = -1), times ``step``
    frames. A button (note) on a value action needs a fixed ``value`` (``w1``/``w2`` for
    weights). A cc on a button action (play, cue, load ...) fires when the value crosses 64
    upwards (buttons send 127 pressed, 0 released).
Errors
    Every problem of a file is reported at once, each as ``file:line: what``: unknown action,
    missing or bad deck, channel/cc/note out of range, a missing range, a duplicate binding.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from kagura.runner.errors import InputError
from kagura.runner.yamlines import read_yaml
from ..motion.mixer import ACTIONS

__all__ = ["Control", "Mapping", "read_mapping", "DECK_ACTIONS", "VALUE_ACTIONS", "learn", "write_mapping", "unit_to_raw"]

#: actions that act on one deck (need ``deck: A`` or ``deck: B``)
DECK_ACTIONS = ("load", "play", "pause", "toggle", "speed", "sync", "scrub", "cue")
#: actions whose value a fader/knob sets (continuous)
VALUE_ACTIONS = ("crossfader", "speed", "master_bpm", "weights", "scrub")
_DEFAULT_RANGE = {"crossfader": (0.0, 1.0), "weights": (0.0, 1.0)}
_RELATIVE = {True: "offset64", "offset64": "offset64", "twos_complement": "twos_complement"}
_KEYS = {"cc", "note", "pitchwheel", "channel", "action", "deck", "clip", "target", "value", "over", "range",
         "relative", "step", "toggle", "invert", "w1", "w2", "doc", "type", "control", "do"}


@dataclass
class Control:
    """One binding of a mapping (see the module docs)."""

    kind: str  # "cc", "note" or "pitchwheel"
    number: int | None  # cc or note number; None for pitchwheel
    channel: int | None  # None: any channel
    action: str
    line: int
    args: dict = field(default_factory=dict)  # fixed arguments: deck, clip, target, value, over, w1, w2
    range: tuple | None = None
    relative: str | None = None
    step: float = 1.0
    toggle: bool = False
    invert: bool = False

    def describe(self) -> str:
        ch = "any channel" if self.channel is None else f"channel {self.channel}"
        return f"{self.kind}{'' if self.number is None else ' ' + str(self.number)} on {ch}"


def _number(v, lo, hi):
    return isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi


def _parse_control(c, where: str, line: int, problems: list) -> Control | None:
    """One mapping entry -> Control, appending every problem found to ``problems``."""
    n0 = len(problems)

    def bad(msg):
        problems.append(f"{where}:{line}: {msg}")

    if not isinstance(c, dict):
        bad(f"a control must be a mapping like {{cc: 7, action: crossfader}}, got {c!r}")
        return None
    unknown = sorted(set(c) - _KEYS)
    if unknown:
        bad(f"unknown key(s) {', '.join(map(str, unknown))}; known: {', '.join(sorted(_KEYS - {'type', 'control', 'do'}))}")
    c = dict(c)
    # the set-file spelling (kagura.nodes.motion.sets): type/control/do
    typ = c.pop("type", None)
    if "control" in c:
        c.setdefault("cc", c.pop("control"))
    if "do" in c:
        c.setdefault("action", c.pop("do"))
    if typ == "pitchwheel":
        c.setdefault("pitchwheel", True)
    elif typ not in (None, "control_change", "note_on", "note_off"):
        bad(f"type must be control_change, note_on or pitchwheel, got {typ!r}")
    kinds = [k for k in ("cc", "note", "pitchwheel") if c.get(k) is not None and c.get(k) is not False]  # cc 0 is a binding
    if len(kinds) != 1:
        bad("a control needs exactly one binding: cc: N, note: N or pitchwheel: true"
            + (f" (got {', '.join(kinds)})" if kinds else ""))
        return None
    kind = kinds[0]
    number = None
    if kind != "pitchwheel":
        number = c[kind]
        if not _number(number, 0, 127):
            bad(f"{kind} number must be an integer 0..127, got {number!r}")
    channel = c.get("channel")
    if channel is not None and not _number(channel, 0, 15):
        bad(f"channel must be an integer 0..15 (0-based, as mido counts), got {channel!r}")
    action = c.get("action")
    if action not in ACTIONS:
        bad(f"unknown action {action!r}; actions: {', '.join(ACTIONS)}")
        return None
    args = {k: c[k] for k in ("deck", "clip", "target", "value", "over", "w1", "w2") if k in c}
    if action in DECK_ACTIONS:
        if "deck" not in c:
            bad(f"action {action!r} needs a deck (deck: A or deck: B)")
        elif c["deck"] not in ("A", "B"):
            bad(f"deck must be A or B, got {c['deck']!r}")
    elif "deck" in c:
        bad(f"action {action!r} takes no deck")
    if action == "load":
        clip = c.get("clip")
        if clip is None:
            bad("a load control needs clip: (a library clip name or index)")
        elif not (isinstance(clip, str) or _number(clip, 0, 10 ** 6)):
            bad(f"clip must be a name or an index >= 0, got {clip!r}")
    if action == "cue":
        tgt = c.get("target")
        if tgt is None:
            bad("a cue control needs target: best (the best E_trans beat) or a beat index")
        elif tgt != "best" and not _number(tgt, 0, 10 ** 6):
            bad(f"cue target must be 'best' or a beat index >= 0, got {tgt!r}")
    continuous = kind in ("cc", "pitchwheel") and action in VALUE_ACTIONS and "value" not in c
    rng = None
    if "range" in c:
        r = c["range"]
        ok = (isinstance(r, (list, tuple)) and len(r) == 2
              and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in r) and r[0] != r[1])
        if not ok:
            bad(f"range must be two different numbers [low, high], got {r!r}")
        else:
            rng = (float(r[0]), float(r[1]))
            if action in ("crossfader", "weights") and not (0 <= min(rng) and max(rng) <= 1):
                bad(f"a {action} range must lie in [0, 1], got {list(r)}")
            if action == "speed" and not (0 < min(rng) and max(rng) <= 4):
                bad(f"a speed range must lie in (0, 4], got {list(r)}")
            if action == "master_bpm" and not min(rng) > 0:
                bad(f"a master_bpm range must be positive, got {list(r)}")
    relative = None
    if c.get("relative") is not None and c.get("relative") is not False:
        relative = _RELATIVE.get(c["relative"])
        if relative is None:
            bad(f"relative must be offset64 (or true) or twos_complement, got {c['relative']!r}")
        elif kind != "cc" or action != "scrub":
            bad("relative: only a cc bound to scrub (a jog wheel) reads a relative encoder")
    if continuous and rng is None and relative is None:
        if action in _DEFAULT_RANGE:
            rng = _DEFAULT_RANGE[action]
        elif action == "scrub":
            bad("a scrub fader needs relative: offset64/twos_complement (a jog wheel) or a range in frames")
        else:
            bad(f"a {action} fader needs range: [low, high] (e.g. speed [0.92, 1.08], master_bpm [60, 180])")
    if kind == "note" and action in VALUE_ACTIONS:
        if action == "weights" and not ("w1" in c and "w2" in c):
            bad("a weights button needs w1: and w2:")
        elif action != "weights" and "value" not in c:
            bad(f"a button (note) bound to {action!r} needs a fixed value:")
    step = c.get("step", 1.0)
    if not isinstance(step, (int, float)) or isinstance(step, bool) or step == 0:
        bad(f"step must be a non-zero number of frames, got {step!r}")
        step = 1.0
    toggle = bool(c.get("toggle", False))
    if toggle and action != "sync":
        bad("toggle: only applies to sync (a SYNC button that switches on and off)")
    if len(problems) > n0:
        return None
    return Control(kind=kind, number=number, channel=channel, action=action, line=line, args=args, range=rng,
                   relative=relative, step=float(step), toggle=toggle, invert=bool(c.get("invert", False)))


def _delta(relative: str, raw: int) -> int:
    """An endless encoder's move: offset64 (64 = none) or two's complement (1 = +1, 127 = -1)."""
    return raw - 64 if relative == "offset64" else (raw - 128 if raw >= 64 else raw)


def _unit(kind: str, raw: int) -> float:
    """A fader's raw value on [0, 1], with the centre detent (cc 64, pitchwheel 0) at exactly 0.5,
    so a tempo fader at its centre gives speed 1 and a centred crossfader an even mix."""
    if kind == "cc":
        return raw / 128.0 if raw <= 64 else 0.5 + (raw - 64) / 126.0
    return (raw + 8192) / 16384.0 if raw <= 0 else 0.5 + raw / 16382.0


def unit_to_raw(kind: str, x: float) -> int:
    """Inverse of the fader scaling: the raw value whose unit position is nearest ``x``."""
    if kind == "cc":
        return int(round(128.0 * x)) if x <= 0.5 else int(round(64 + 126.0 * (x - 0.5)))
    return int(round(16384.0 * x - 8192)) if x <= 0.5 else int(round(16382.0 * (x - 0.5)))


class Mapping:
    """A controller mapping: turns MIDI messages into mixer action dicts.

    Parameters
    ----------
    controls : list of Control
    path : str
        Where it came from (named in the actions' ``source``).

    Notes
    -----
    Stateful only where a controller is: a cc bound to a button fires on the upward
    crossing of 64, and a SYNC toggle remembers whether it is on.
    """

    def __init__(self, controls: list, path: str = "mapping", name: str = ""):
        self.controls = list(controls)
        self.path = str(path)
        self.name = name or Path(self.path).stem
        self._index: dict = {}
        for c in self.controls:
            self._index.setdefault((c.kind, c.number), []).append(c)
        self._last_cc: dict = {}
        self._sync_on: dict = {}

    def _match(self, msg):
        """(control, raw value) a message moves, or None: read_mapping allows one control per
        binding and channel, so there is at most one."""
        t = msg.type
        if t == "control_change":
            key, raw = ("cc", msg.control), msg.value
        elif t == "note_on" and msg.velocity > 0:
            key, raw = ("note", msg.note), None
        elif t == "pitchwheel":
            key, raw = ("pitchwheel", None), msg.pitch
        else:
            return None
        for c in self._index.get(key, ()):
            if c.channel is None or c.channel == msg.channel:
                return c, raw
        return None

    def actions(self, msg) -> list[dict]:
        """Mixer actions for one mido message (empty when no control matches).

        Returns
        -------
        actions : list of dict
            Each as ``Mixer.apply`` takes it (``{"do": "crossfader", "value": 0.5}``), plus
            ``"source": "FILE:LINE"``, the mapping entry that made it.
        """
        hit = self._match(msg)
        a = None if hit is None else self._action(hit[0], hit[1], msg.channel)
        if msg.type == "control_change":
            self._last_cc[(msg.channel, msg.control)] = msg.value
        return [] if a is None else [a]

    def frame_actions(self, messages, max_buttons: int = 8) -> tuple[list[dict], int]:
        """Mixer actions for one frame's messages, with bounded work: continuous controls
        coalesced, buttons kept in order.

        A fader, knob or pitchwheel (a value action with a range) gives one action per
        frame, for the last value it sent; a jog wheel (relative) one action for the sum of
        its moves. A button (a note, or a cc bound to a button action) gives each press, in
        order, at most ``max_buttons`` per frame. Each coalesced control's action takes the
        place of its last message among the buttons. The mixer ends the frame in the state
        that applying every message one by one would leave (a fader's intermediate values
        within one frame are never seen; a scrub that hits the clip's end is clipped once).

        Parameters
        ----------
        messages : iterable of mido.Message
            One frame's messages, in arrival order; other objects than MIDI messages and
            messages no control is bound to cost one look-up each.
        max_buttons : int
            Button presses kept per frame: a flood of presses cannot make the mixer and the
            recorder do unbounded work (a performer presses far fewer than 8 in 16.7 ms).

        Returns
        -------
        actions : list of dict
            As :meth:`actions` gives them.
        dropped : int
            Button presses beyond ``max_buttons``.
        """
        slots: dict = {}   # (control id, channel) -> [seq, control, raw or summed delta, channel]
        buttons = []       # (seq, action)
        dropped = 0
        for seq, msg in enumerate(messages):
            if getattr(msg, "type", None) is None:
                continue
            hit = self._match(msg)
            if hit is None:
                continue
            c, raw = hit
            if c.kind != "note" and (c.range is not None or c.relative is not None):
                key = (id(c), msg.channel)
                slot = slots.get(key)
                if c.relative is not None:
                    d = _delta(c.relative, raw)
                    if slot is None:
                        slots[key] = [seq, c, d, msg.channel]
                    else:
                        slot[0], slot[2] = seq, slot[2] + d
                elif slot is None:
                    slots[key] = [seq, c, raw, msg.channel]
                else:
                    slot[0], slot[2] = seq, raw
                if c.kind == "cc":
                    self._last_cc[(msg.channel, msg.control)] = raw
                continue
            for a in self.actions(msg):
                if len(buttons) >= max_buttons:
                    dropped += 1
                else:
                    buttons.append((seq, a))
        if not slots:
            return [a for _, a in buttons], dropped
        faders = []
        for seq, c, v, ch in slots.values():
            a = self._action(c, v, ch, summed=c.relative is not None)
            if a is not None:
                faders.append((seq, a))
        return [a for _, a in sorted(buttons + faders, key=lambda x: x[0])], dropped

    def _action(self, c: Control, raw, channel, summed: bool = False) -> dict | None:
        """The action of control `c` for a raw value (for a jog wheel with ``summed``: a
        delta already decoded and summed over a frame)."""
        a = {"do": c.action, **c.args}
        if c.kind == "cc" and c.relative is not None:
            d = raw if summed else _delta(c.relative, raw)
            if d == 0:
                return None
            a["value"] = float(d * c.step)
        elif raw is not None and c.range is not None:
            x = _unit(c.kind, raw)
            x = 1.0 - x if c.invert else x
            lo, hi = c.range
            v = lo + x * (hi - lo)
            if c.action == "weights":
                a["w1"], a["w2"] = 1.0 - v, v
            else:
                a["value"] = float(v)
        elif c.kind == "cc":
            # a button sending cc: fire on the press (the upward crossing of 64) only
            if raw < 64 or self._last_cc.get((channel, c.number), 0) >= 64:
                return None
        if c.toggle:
            key = a.get("deck")
            on = not self._sync_on.get(key, False)
            self._sync_on[key] = on
            a["value"] = on
        a["source"] = f"{self.path}:{c.line}"
        return a

    def bindings(self) -> list[str]:
        """One line per control, for a listing."""
        return [f"{c.describe():<24} -> {c.action} {c.args}" for c in self.controls]


def read_mapping(path) -> Mapping:
    """Read and check a controller mapping (see the module docs).

    Raises
    ------
    InputError
        Every problem of the file, one ``file:line: what`` per line.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"controller mapping {path}: no such file")
    doc = read_yaml(path, what="controller mapping")
    data = doc.data
    if not isinstance(data, dict) or not isinstance(data.get("controls"), list):
        raise InputError(f"{path}:1: a mapping needs a 'controls' list (see kagura.nodes.live.controller)")
    unknown = sorted(set(data) - {"kagura_mapping", "name", "doc", "controls"})
    problems = [f"{path}:1: unknown key(s) {', '.join(map(str, unknown))}; known: kagura_mapping, name, doc, controls"] \
        if unknown else []
    controls, seen = [], {}
    for k, entry in enumerate(data["controls"]):
        line = doc.line("controls", k)
        c = _parse_control(entry, str(path), line, problems)
        if c is None:
            continue
        # a binding with no channel listens on all 16, so it clashes with any channel
        chans = range(16) if c.channel is None else [c.channel]
        clash = next((seen[(c.kind, c.number, ch)] for ch in chans if (c.kind, c.number, ch) in seen), None)
        if clash is not None:
            problems.append(f"{path}:{line}: {c.describe()} is already bound at line {clash.line} "
                            f"(to {clash.action}); one control, one action")
            continue
        for ch in chans:
            seen[(c.kind, c.number, ch)] = c
        controls.append(c)
    if problems:
        head = f"controller mapping {path}: {len(problems)} problem{'s' * (len(problems) > 1)}\n"
        raise InputError(head + "\n".join(problems))
    return Mapping(controls, str(path), str(data.get("name", "")))


def write_mapping(path, entries: list[dict], name: str = "learned") -> Path:
    """Write mapping entries (dicts as in the module docs) as a mapping file, one per line."""
    import yaml

    path = Path(path)
    lines = ["kagura_mapping: 1", f"name: {yaml.safe_dump(name).strip().removesuffix('...').strip()}", "controls:"]
    for e in entries:
        lines.append("  - " + yaml.safe_dump(e, default_flow_style=True, sort_keys=False).strip())
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def learn(source, wanted: list[dict], timeout_s: float = 10.0, out=None, on_prompt=print, clock=None,
          sleep=None) -> list[dict]:
    """MIDI learn: for each wanted action, bind the next control the performer moves.

    Parameters
    ----------
    source : str or a source object
        A spec for :func:`kagura.nodes.live.midi.open_source`, or an open source.
    wanted : list of dict
        Actions to bind, e.g. ``{"action": "crossfader"}``, ``{"action": "toggle", "deck": "A"}``
        (the fixed arguments of the entry: deck, target, range ...).
    timeout_s : float
        How long to wait for each; an action nobody moves a control for is skipped.
    out : str or Path or None
        Write the mapping file there.
    on_prompt : callable(str)
        Shows "move the control for ..." and what was bound.

    Returns
    -------
    entries : list of dict
        The mapping entries bound (checked by :func:`read_mapping` when written).
    """
    import time

    from .midi import open_source

    clock = clock or time.monotonic
    sleep = sleep or time.sleep
    src = open_source(source) if isinstance(source, str) else source
    entries, taken = [], set()
    try:
        for w in wanted:
            label = " ".join(str(v) for v in w.values())
            on_prompt(f"move the control for: {label}")
            t_end = clock() + timeout_s
            bound = None
            while bound is None and clock() < t_end:
                for _, msg in src.poll(clock()):
                    key = None
                    if msg.type == "control_change":
                        key = ("cc", msg.control, msg.channel)
                    elif msg.type == "note_on" and msg.velocity > 0:
                        key = ("note", msg.note, msg.channel)
                    elif msg.type == "pitchwheel":
                        key = ("pitchwheel", True, msg.channel)
                    if key is None or key in taken:
                        continue  # one control, one action: a control already bound is ignored
                    taken.add(key)
                    bound = {key[0]: key[1], "channel": key[2], **w}
                    if key[0] == "cc" and w.get("action") == "scrub" and "relative" not in w:
                        bound["relative"] = "offset64"
                    break
                else:
                    sleep(0.005)
            if bound is None:
                on_prompt(f"  nothing moved in {timeout_s:g} s: {label} skipped")
            else:
                on_prompt(f"  bound {bound}")
                entries.append(bound)
    finally:
        if isinstance(source, str):
            src.close()
    if out is not None:
        write_mapping(out, entries)
        read_mapping(out)  # what learn wrote must read back
    return entries
