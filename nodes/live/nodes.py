"""Live-mode input node declarations: MIDI in, controller mapping, the demo performance."""
from __future__ import annotations

from typing import Annotated

from kagura.runner import InputFile, OutputFile, Param, StopLive, atomic_path, node, note
from kagura.runner.types import File
from kagura.nodes.audio.types import SongInfo
from kagura.nodes.core.types import MotionClip
from kagura.nodes.motion.types import MotionLibrary, TransitionTable


@node("live.midi_in", version=1, output="messages")
class MidiIn:
    """MIDI in: an event source (socket:HOST:PORT, file:PATH.mid or port:NAME) on the live bus.

    Every message becomes an event (its `source` is this node's name) that all live nodes
    see; the output port lists this frame's messages too. With no `source`, the connected
    `file` (e.g. live.demo_performance) plays. A socket listens on 127.0.0.1 unless told
    otherwise; a controller bridge connects with mido.sockets.connect(host, port).
    """

    def __init__(self, *,
                 source: Annotated[str, Param("socket:HOST:PORT, file:PATH.mid, port:NAME; empty: the `file` input")] = "",
                 until_end: Annotated[bool, Param("stop the loop when a file source has played out")] = True,
                 tail_s: Annotated[float, Param("seconds to run on after a file's last message", ge=0)] = 2.0):
        from ..live.midi import open_source

        self.until_end = until_end
        self.tail_s = float(tail_s)
        # the source opens at once, so a bad spec or a busy port fails before the show starts
        self.src = open_source(source) if source else None
        self._got = []

    def poll(self, now: float) -> list:
        if self.src is None:
            return []
        got = self._got = self.src.poll(now)
        end = getattr(self.src, "end_time", None)
        if self.until_end and getattr(self.src, "exhausted", False) and now >= end + self.tail_s:
            raise StopLive(f"the MIDI file played out ({end:.2f} s + {self.tail_s:g} s tail)")
        return got

    def tick(self, t: float, events: list, file: File | None = None) -> list:
        if self.src is None:
            if file is None:
                from kagura.runner.errors import InputError

                raise InputError("live.midi_in needs a source (socket:HOST:PORT, file:PATH.mid, port:NAME) "
                                 "or a connected file")
            from ..live.midi import FileSource

            # a connected file (made by the batch part) opens on frame 0; its messages
            # become due from frame 1 on, stamped with their own times
            self.src = FileSource(file.path)
        got, self._got = self._got, []
        return [m for _, m in got]

    def close(self):
        if self.src is None:
            return
        stats = getattr(self.src, "stats", None)
        self.src.close()
        if stats is not None:
            s = stats()
            lost = {k: s[k] for k in ("bytes_dropped", "sysex_dropped", "stray", "evicted", "refused", "dropped")
                    if s.get(k)}
            links = f"; {s['connected']} connection(s), {s['disconnected']} lost" if "connected" in s else ""
            note(f"{s['received']} MIDI messages{links}"
                 + ("; " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in lost.items()) if lost else ""))


@node("live.controller", version=1, output="actions")
class Controller:
    """A controller mapping (YAML): this frame's MIDI events -> DanceDJ mixer actions.

    Entries bind a cc, note or pitchwheel to an action of motion.mixer.ACTIONS (crossfader,
    speed, scrub, play, cue best, sync, weights, load ...); see docs/live.md. Every problem of
    the file is reported with its line when the graph starts.
    """

    def __init__(self, *,
                 mapping: Annotated[str, InputFile("controller mapping YAML (graphs/controllers/ddj.yaml)")],
                 source: Annotated[str, Param("only events from this source node (empty: all)")] = "",
                 max_buttons: Annotated[int, Param("button presses kept per frame (the rest are dropped and counted)", ge=1)] = 8):
        from ..live.controller import read_mapping

        self.mapping = read_mapping(mapping)
        self.source = source
        self.max_buttons = int(max_buttons)
        self.dropped = 0

    def tick(self, t: float, events: list) -> list:
        # faders coalesced to their last value of the frame, buttons in order: the mixer and
        # the recorder do bounded work whatever a controller sends
        src = self.source
        msgs = [e.message for e in events if not src or e.source == src]
        if not msgs:
            return []
        out, dropped = self.mapping.frame_actions(msgs, self.max_buttons)
        self.dropped += dropped
        return out

    def close(self):
        if self.dropped:
            note(f"{self.dropped} button presses dropped (more than {self.max_buttons} in a frame)")


@node("live.offline_set", version=1, output="clip")
def offline_set(library: MotionLibrary, table: TransitionTable | None = None, song: SongInfo | None = None, *,
                set_file: Annotated[str, InputFile("set file: YAML actions and a MIDI recording (`midi: {file, mapping}`)")],
                fps: Annotated[float | None, Param("output frame rate (default: the set's, else the library's)", gt=0)] = None,
                duration: Annotated[float | None, Param("seconds (default: the set's, else the music's)", gt=0)] = None,
                name: Annotated[str, Param("clip name")] = "mix",
                ) -> MotionClip:
    """motion.offline_set for a set with a recorded controller performance: the MIDI messages
    become mixer actions through the same controller mapping `kagura live` applies."""
    from kagura.nodes.motion.library import song_music
    from kagura.nodes.motion.sets import render_set_clip

    from .sets import load_set

    return render_set_clip(load_set(set_file), library, table, song_music(song), fps=fps, duration=duration, name=name)


@node("live.demo_performance", version=1, output="file")
def demo_performance(*,
                     mapping: Annotated[str, InputFile("controller mapping the performer plays")],
                     bpm: Annotated[float, Param("tempo of the music the set is mixed to", gt=0)] = 120.0,
                     lead_in_s: Annotated[float, Param("time of the music's first beat (s)", ge=0)] = 0.5,
                     until_beat: Annotated[float | None, Param("drop the script's gestures from this beat on", ge=0)] = None,
                     path: Annotated[str, OutputFile("MIDI file to write")] = "demo_performance.mid") -> File:
    """A scripted DJ performance (loads, PLAY, SYNC, CUE best, crossfades, jog, tempo fader)
    played on a controller mapping and recorded as a MIDI file: the demo input of live DanceDJ."""
    from ..live.controller import read_mapping
    from ..live.demo import perform, write_midi

    msgs = perform(read_mapping(mapping), bpm=bpm, lead_in_s=lead_in_s, until_beat=until_beat)
    with atomic_path(path) as tmp:
        write_midi(tmp, msgs, bpm=bpm)
    return File(path)


from typing import NamedTuple  # noqa: E402 - the MIDI clock node's part of this file starts here


class MidiClockOut(NamedTuple):
    actions: list
    clock: dict


@node("live.midi_clock", version=1)
class MidiClock:
    """Follow the DJ's MIDI clock (tempo and beat, seed section 5.3): the master clock's actions.

    Passes the controller's `actions` through first, then appends `master_bpm` when the
    fitted tempo moved by more than `min_change_bpm` and twice its spread, and `master_phase` (the DJ's beat at
    this frame) when the mixer's master would drift from the clock's beat by more than
    `phase_tol` beats, or with each new tempo. Synced decks follow the master through their
    sync gain. With no clock messages nothing is added: the actions pass through unchanged.
    The `clock` output is the follower's view: {"bpm", "spread_bpm", "beat" (None while
    stopped), "running", "pulses", "changes"}; bpm is None until a clock has been heard.
    """

    #: a tempo fit less sure than this (its standard error, BPM) sends nothing: 12 pulses
    #: give about 2.4 BPM, 24 pulses (one beat) about 0.9 at 60 fps
    MAX_SPREAD_BPM = 1.5

    def __init__(self, *,
                 source: Annotated[str, Param("only events from this source node (empty: all)")] = "",
                 min_change_bpm: Annotated[float, Param("tempo hysteresis: ignore smaller changes (BPM)", ge=0)] = 0.5,
                 phase: Annotated[bool, Param("align the master's beat with the clock's (needs start/continue)")] = True,
                 phase_tol: Annotated[float, Param("re-align the beat when it is off by more than this (beats)", gt=0)] = 0.02,
                 window_beats: Annotated[float, Param("beats of pulses the tempo is fitted over (at most)", gt=0)] = 4.0):
        from ..live.clock import CLOCK_TYPES, MidiClockFollower

        self.follower = MidiClockFollower(window_beats=window_beats)
        self.types = CLOCK_TYPES
        self.source = source
        self.min_change = float(min_change_bpm)
        self.phase = bool(phase)
        self.tol = float(phase_tol)
        self.sent_bpm = None    # the tempo the mixer's master runs at, as far as this node knows
        self.model = None       # (beat, at): the master's beat at `at`, after this node's last phase
        self._last_t = None
        self._step = None       # the loop's frame period (the smallest step of t seen)
        self._wall0 = None      # the loop's start on the wall clock (the earliest tick's wall - t)
        self._prev_now = None   # the previous tick's time on the wall clock, in loop seconds
        self._silent = {"bpm": None, "spread_bpm": None, "beat": None, "running": False, "pulses": 0, "changes": 0}

    def tick(self, t: float, events: list, actions: list) -> MidiClockOut:
        from kagura.runner import loop_time

        if self._last_t is not None and t > self._last_t:
            step = t - self._last_t
            self._step = step if self._step is None else min(self._step, step)
            # stamping moves a pulse by less than a frame: a tempo change is more than that
            self.follower.change_s = max(self._step, 0.004)
        self._last_t = t
        # Sources that stamp on arrival (a socket's or port's reader thread; a file's own
        # times) give each pulse its time to a fraction of a millisecond: those stamps are fed
        # as they are. Frame stamps say only "since the previous poll" (16.7 ms at 60 fps,
        # where pulses are 20.8 ms apart at 120 BPM), so the messages of sources that do not
        # stamp are spread evenly over the interval between the two polls, message i at
        # (i + 1/2) / n of it; so are stamps at the frame's own t, which a source clips there
        # when the message came while this frame ran late. The polls are taken on the loop's
        # clock (kagura.runner.loop_time): t plus how late this tick is against the earliest
        # one, the stamps' clock less the same earliest lateness. In --fast runs, and outside
        # a loop, no tick is late by this measure: one unstamped message is half a frame before t.
        wall = loop_time()      # the loop's clock: t itself in --fast runs (deterministic)
        off = 0.0 if wall is None else wall - t
        if self._wall0 is None or off < self._wall0:
            self._wall0 = off
        now = t + (off - self._wall0)
        prev = now if self._prev_now is None else self._prev_now
        self._prev_now = now
        f = self.follower
        mine = [e for e in events
                if (not self.source or e.source == self.source) and getattr(e.message, "type", None) in self.types]
        seen = bool(mine)
        timed = [e for e in mine if e.stamped and e.t < t]
        rest = [e for e in mine if not (e.stamped and e.t < t)]
        for e in timed:
            f.feed(e.t - self._wall0, e.message)
        if rest:
            lo = max(prev, timed[-1].t - self._wall0) if timed and rest[0].stamped else prev
            for i, e in enumerate(rest):
                f.feed(lo + (now - lo) * (i + 0.5) / len(rest), e.message)
        for a in actions:  # a performer's own tempo change: the master keeps its beat, new tempo
            if a.get("do") == "master_bpm" and self.model is not None:
                self.model = (self._master_beat(t), t)
                self.sent_bpm = float(a["value"])
        if not seen and self.model is None and f.pulses == 0:
            return {"actions": actions, "clock": self._silent}
        out = None
        bpm = f.bpm
        if bpm is not None and f.spread_bpm > self.MAX_SPREAD_BPM:
            bpm = None  # a young fit (just after a start or a tempo change): not sure enough yet
        # hysteresis: a new tempo only when it is both more than min_change_bpm and more than
        # twice the estimate's spread away (a young fit wanders by BPMs; it must not spam)
        if bpm is not None and (self.sent_bpm is None
                                or abs(bpm - self.sent_bpm) > max(self.min_change, 2.0 * f.spread_bpm)):
            out = list(actions) + [{"do": "master_bpm", "value": round(bpm, 3)}]
            if self.model is not None:
                self.model = (self._master_beat(t), t)
            self.sent_bpm = round(bpm, 3)
        if self.phase and self.sent_bpm is not None and bpm is not None:
            b = f.beat(t)
            if b is not None and (out is not None or self.model is None or abs(b - self._master_beat(t)) > self.tol):
                out = (out if out is not None else list(actions)) + [{"do": "master_phase", "beat": round(b, 5), "at": t}]
                self.model = (round(b, 5), t)
        return {"actions": actions if out is None else out,
                "clock": {"bpm": f.bpm, "spread_bpm": f.spread_bpm, "beat": f.beat(t), "running": f.running,
                          "pulses": f.pulses, "changes": f.changes}}

    def _master_beat(self, t: float) -> float:
        b0, at = self.model
        return b0 + (t - at) * self.sent_bpm / 60.0


@node("live.osc_out", version=1, output="sent")
class OscOut:
    """OSC out (VMC protocol and kagura's /kagura/ addresses, docs/live.md): one bundle a frame over UDP.

    Sends the mixer frame's pose (`/VMC/Ext/Root/Pos`, `/VMC/Ext/Bone/Pos` name, position xyz,
    quaternion xyzw, Unity's left-handed frame), deck state, beat and bpm (`/kagura/...`), the
    MIDI clock's tempo, and the face's ARKit weights (`/VMC/Ext/Blend/Val` name value, then
    `/VMC/Ext/Blend/Apply`) to VTuber tools and engines. Each input is optional. With `to`
    empty the node sends nothing (a graph's off switch). The output is the number of frames
    sent so far.
    """

    def __init__(self, *,
                 to: Annotated[str, Param("HOST:PORT to send to (VMC's usual 39539); empty: send nothing")] = "127.0.0.1:39539",
                 max_shapes: Annotated[int, Param("blendshape weights sent a frame (at most)", ge=0)] = 64,
                 max_datagram: Annotated[int, Param("bytes per UDP datagram; a larger frame is split into bundles", ge=512, le=65507)] = 8192):
        from ..live.osc import OscSender, parse_destination

        self.sender = OscSender(*parse_destination(to), max_datagram=max_datagram) if to else None
        self.max_shapes = int(max_shapes)
        self._names = None

    def tick(self, t: float, events: list, frame: dict | None = None, face: dict | None = None,
             clock: dict | None = None) -> int:
        if self.sender is None:
            return 0
        from ..live.osc import UNITY_BONES, frame_messages

        if frame is not None and self._names is None:
            self._names = [UNITY_BONES.get(j, j) for j in frame["joints"]]
        msgs = frame_messages(self.sender, frame, face, clock, self._names, self.max_shapes)
        if msgs:
            self.sender.send(msgs)
        return self.sender.sent

    def close(self):
        if self.sender is None:
            return
        s = self.sender
        note(f"OSC: {s.sent} frames in {s.datagrams} datagrams to {s.addr[0]}:{s.addr[1]}"
             + (f"; {s.dropped} dropped (send buffer full)" if s.dropped else ""))
        s.close()


@node("live.link_clock", version=1)
class LinkClock:
    """Ableton Link as the master clock (optional extra `kagura[link]`, aalink), beside live.midi_clock.

    Joins the Link session on the machine's networks (or starts one at `bpm`). Passes the
    controller's `actions` through first, then appends `master_bpm` when the session's
    tempo moved by more than `min_change_bpm`, and `master_phase` (the session's beat now)
    with each new tempo and whenever the mixer's master would be more than `phase_tol`
    beats off it. A performer's own `master_bpm` action is proposed to the session, so
    kagura can lead the other peers too. The `clock` output: {"bpm", "beat" (the session's
    at this frame), "phase", "peers", "running"}. In --fast runs the beat is the session's as
    if the show ran in real time from its first frame.
    """

    def __init__(self, *,
                 bpm: Annotated[float, Param("tempo offered to a new session (a joined session keeps its own)", gt=0)] = 120.0,
                 quantum: Annotated[float, Param("beats over which Link aligns phase (4: a bar)", gt=0)] = 4.0,
                 min_change_bpm: Annotated[float, Param("ignore smaller tempo changes (BPM)", ge=0)] = 0.01,
                 phase_tol: Annotated[float, Param("re-align the beat when it is off by more than this (beats)", gt=0)] = 0.02):
        from ..live.link import open_link

        self.session = open_link(bpm, quantum)
        self.min_change = float(min_change_bpm)
        self.tol = float(phase_tol)
        self.sent_bpm = None
        self.model = None       # (beat, at): the master's beat at `at` after this node's last phase
        self._t0 = None         # (Link's clock, the loop's clock) at the first tick

    def tick(self, t: float, events: list, actions: list) -> MidiClockOut:
        s = self.session
        for a in actions:  # the performer's tempo: the whole session follows
            if a.get("do") == "master_bpm":
                s.set_tempo(float(a["value"]))
                self.sent_bpm = float(a["value"])
                if self.model is not None:
                    b0, at = self.model
                    self.model = (b0 + (t - at) * self.sent_bpm / 60.0, t)
        from kagura.runner import loop_time

        st = s.state()
        # the session's beat at this frame, not at the moment of reading: Link's clock is
        # tied to the loop's (the wall clock in real time, t in --fast runs) at the first tick,
        # so a --fast render sees the session as if the show ran in real time from its start
        wall = loop_time()
        lt = t if wall is None else wall
        if self._t0 is None:
            self._t0 = (st["time_s"], lt)
        at = self._t0[0] + (lt - self._t0[1])
        b = st["beat"] + (at - st["time_s"]) * st["bpm"] / 60.0
        out = None
        if self.sent_bpm is None or abs(st["bpm"] - self.sent_bpm) > self.min_change:
            self.sent_bpm = round(st["bpm"], 4)
            out = list(actions) + [{"do": "master_bpm", "value": self.sent_bpm}]
        if out is not None or self.model is None or \
                abs(b - (self.model[0] + (t - self.model[1]) * self.sent_bpm / 60.0)) > self.tol:
            out = (out if out is not None else list(actions)) + [{"do": "master_phase", "beat": round(b, 5), "at": t}]
            self.model = (round(b, 5), t)
        return {"actions": actions if out is None else out,
                "clock": {"bpm": st["bpm"], "beat": b, "phase": b % s.link.quantum, "peers": st["peers"], "running": True}}

    def close(self):
        self.session.close()
