"""View node declarations: the DanceDJ browser screen as a live sink, the page's microphone as a live source."""
from __future__ import annotations

from typing import Annotated

from kagura.runner import InputFile, OutputFile, Param, node, note
from kagura.nodes.core.types import Rig


@node("view.dance", version=2, output="clients")
class DanceView:
    """Show the live DanceDJ mix in browsers: decks A and B, the mix, the face, timelines, beat bars.

    Serves the seed's performer screen (section 5.5, figs. 5.2 and 5.6) on http://HOST:PORT/
    and the audience (projector) view, the mixed character alone, on /?audience=1. The server
    starts on the first tick and prints both URLs on stderr; every frame is pushed to every
    connected browser over a WebSocket (/ws). A slow or closed browser skips frames and never
    delays the loop. With `face` (face.live_predict's frame) the pages draw the face next to
    the dancer: the `rig`'s front projection with the weights applied, or the ARKit weight
    bars without a rig. With a view.microphone on the same port, the face returns to neutral
    while the microphone is off. With `character` (a skinned glTF such as Khronos' Cesium Man)
    the 3D stage draws it instead of the mannequin, posed by bone directions through the two
    skeletons' profiles (nodes/motion/profiles). Output: the number of browsers connected now. See
    docs/live_view.md.
    """

    def __init__(self, *, host: Annotated[str, Param("interface to serve on; 0.0.0.0 lets other machines connect")] = "127.0.0.1",
                 port: Annotated[int, Param("TCP port; 0 picks a free one", ge=0, le=65535)] = 8765,
                 open_browser: Annotated[bool, Param("open the performer's page in the default browser")] = False,
                 character: Annotated[str | None, InputFile("skinned glTF (.glb) drawn on the 3D stage")] = None):
        self.host, self.port, self.open_browser, self.character = host, port, open_browser, character
        self.server = None
        self.faces = None

    def tick(self, t: float, events: list, frame: dict, face: dict | None = None, rig: Rig | None = None) -> int:
        if self.server is None:
            from .server import shared_server

            self.server = shared_server(self.host, self.port)
            if self.character is not None:
                self.server.set_character(self.character)
            url = self.server.url
            note(f"performer screen {url}  audience {self.server.audience_url}")
            if self.open_browser:
                import webbrowser

                webbrowser.open(url)
        msg = None
        if face is not None:
            if self.faces is None:
                from .face import FaceOut

                self.faces = FaceOut(self.server)
            msg = self.faces.tick(face, rig)
        self.server.publish(frame, face=msg)
        return self.server.clients

    def close(self):
        if self.server is None:
            return None
        from .server import release_server

        s = self.server.stats()
        release_server(self.server)
        self.server = None
        note(f"{s['published']} frames published, {s['closed']['count']} browser connection(s), "
             f"{s['dropped']} frames skipped by slow browsers")
        return 0


@node("view.microphone", version=1, output="block")
class Microphone:
    """The singer's microphone at the performer's page, as the live loop's audio input.

    The performer's page (view.dance on the same host and port) captures the microphone when
    the MIC button is pressed (or with ?mic=1) and sends its samples up the page's WebSocket;
    each tick outputs the audio block (kagura.nodes.audio.stream) of what arrived, at `sr`
    Hz, for face.live_predict. While no microphone is on (none yet, the track ended, the page
    closed) the block is silence up to the loop's time, so the show goes on and the face
    stream has no gap. Bounded: messages of 64 KiB at most, one page is the microphone,
    bytes per second beyond `max_rate` times real time and samples beyond `buffer_s` waiting
    are dropped and counted (printed when the loop ends). Browsers allow the microphone on
    http://127.0.0.1 or localhost (a secure context), not on a LAN address without HTTPS.
    With `record`, the blocks the loop received are written as they come (float WAV, silence
    included): the take, to re-render the show offline or to train on. With `at_once` (the
    default) face.live_predict takes the samples the moment they arrive and its face frames go
    to the pages at once, not at the next loop frame (docs/live_view.md, "Latency").
    """

    def __init__(self, *, host: Annotated[str, Param("interface of the page's server (view.dance's)")] = "127.0.0.1",
                 port: Annotated[int, Param("TCP port of the page's server (view.dance's)", ge=0, le=65535)] = 8765,
                 sr: Annotated[int, Param("sample rate of the blocks (Hz): the model's, 24 kHz by default", gt=0)] = 24000,
                 buffer_s: Annotated[float, Param("seconds of audio kept for the loop at most", gt=0)] = 2.0,
                 max_rate: Annotated[float, Param("bytes per second accepted, as a multiple of real time", gt=1)] = 2.0,
                 at_once: Annotated[bool, Param("the predictor takes the audio as it arrives, not at the next "
                                                "frame (face frames leave sooner)")] = True,
                 record: Annotated[str | None, OutputFile("WAV file the received audio is written to (optional)")] = None):
        from .mic import MicInput
        from .server import shared_server

        self.mic = MicInput(sr, max_buffer_s=buffer_s, max_rate=max_rate, at_once=at_once)
        self.take_file = None
        if record:
            from pathlib import Path

            import soundfile as sf

            # written block by block (memory stays flat however long the show), moved into
            # place when the loop ends
            Path(record).parent.mkdir(parents=True, exist_ok=True)
            self.record_path = record
            self.take_file = sf.SoundFile(f"{record}.part", "w", samplerate=int(sr), channels=1,
                                          subtype="FLOAT", format="WAV")
        self.server = shared_server(host, port)
        self.server.mic = self.mic

    def tick(self, t: float, events: list) -> dict:
        from kagura.runner import loop_time

        now = loop_time()
        block = self.mic.take(t if now is None else now)
        if self.take_file is not None and len(block["samples"]):
            self.take_file.write(block["samples"])
        return block

    def close(self):
        import os

        from .server import release_server

        if self.take_file is not None:
            self.take_file.close()
            os.replace(f"{self.record_path}.part", self.record_path)
            note(f"microphone take written to {self.record_path}")
        s = self.mic.stats()
        self.mic.attach(None)
        self.server.mic = None
        release_server(self.server)
        note(f"microphone: {s['blocks']} blocks ({s['bytes'] / 1e6:.2f} MB), {s['starts']} start(s), "
             f"{s['stops']} stop(s), {s['silence_samples'] / self.mic.sr:.1f} s of silence filled in; dropped: "
             f"{s['dropped_rate']} over the rate, {s['dropped_buffer'] / self.mic.sr:.2f} s over the buffer, "
             f"{s['bad']} bad messages")
        return None
