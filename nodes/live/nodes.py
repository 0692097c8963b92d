"""Live-mode input node declarations: MIDI in, controller mapping, the demo performance."""
from __future__ import annotations

from typing import Annotated

from kagura.runner import InputFile, OutputFile, Param, StopLive, atomic_path, node
from kagura.runner.types import File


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
                from ..errors import InputError

                raise InputError("live.midi_in needs a source (socket:HOST:PORT, file:PATH.mid, port:NAME) "
                                 "or a connected file")
            from ..live.midi import FileSource

            # a connected file (made by the batch part) opens on frame 0; its messages
            # become due from frame 1 on, stamped with their own times
            self.src = FileSource(file.path)
        got, self._got = self._got, []
        return [m for _, m in got]

    def close(self):
        if self.src is not None:
            self.src.close()


@node("live.controller", version=1, output="actions")
class Controller:
    """A controller mapping (YAML): this frame's MIDI events -> DanceDJ mixer actions.

    Entries bind a cc, note or pitchwheel to an action of motion.mixer.ACTIONS (crossfader,
    speed, scrub, play, cue best, sync, weights, load ...); see docs/live.md. Every problem of
    the file is reported with its line when the graph starts.
    """

    def __init__(self, *,
                 mapping: Annotated[str, InputFile("controller mapping YAML (graphs/controllers/ddj.yaml)")],
                 source: Annotated[str, Param("only events from this source node (empty: all)")] = ""):
        from ..live.controller import read_mapping

        self.mapping = read_mapping(mapping)
        self.source = source

    def tick(self, t: float, events: list) -> list:
        out = []
        for e in events:
            if self.source and e.source != self.source:
                continue
            msg = e.message
            if getattr(msg, "type", None) is None:
                continue  # not a MIDI message (another kind of source on the bus)
            out += self.mapping.actions(msg)
        return out


@node("live.demo_performance", version=1, output="file")
def demo_performance(*,
                     mapping: Annotated[str, InputFile("controller mapping the performer plays")],
                     bpm: Annotated[float, Param("tempo of the music the set is mixed to", gt=0)] = 120.0,
                     lead_in_s: Annotated[float, Param("time of the music's first beat (s)", ge=0)] = 0.5,
                     until_beat: Annotated[float | None, Param("drop the script's gestures from this beat on")] = None,
                     path: Annotated[str, OutputFile("MIDI file to write")] = "demo_performance.mid") -> File:
    """A scripted DJ performance (loads, PLAY, SYNC, CUE best, crossfades, jog, tempo fader)
    played on a controller mapping and recorded as a MIDI file: the demo input of live DanceDJ."""
    from ..live.controller import read_mapping
    from ..live.demo import perform, write_midi

    msgs = perform(read_mapping(mapping), bpm=bpm, lead_in_s=lead_in_s, until_beat=until_beat)
    with atomic_path(path) as tmp:
        write_midi(tmp, msgs, bpm=bpm)
    return File(path)
