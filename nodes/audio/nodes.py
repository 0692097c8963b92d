"""Audio node declarations: load audio, song information from MIDI or audio, voice features."""
from __future__ import annotations

from typing import Annotated, Literal

from kagura.runner import InputFile, Param, node
from kagura.nodes.core.types import Track

from .types import Audio, SongInfo


@node("audio.load", version=1)
def load(*, path: Annotated[str, InputFile("audio file: WAV, FLAC, OGG or MP3, any rate, mono or stereo")],
         sr: Annotated[int, Param("analysis sample rate (Hz); 24 kHz divides every common capture rate", gt=0)] = 24000,
         on_clipping: Annotated[Literal["warn", "error", "ignore"], Param("what clipped samples do")] = "warn",
         ) -> Audio:
    """Decode an audio file to mono at `sr` Hz, checked (silent audio is an error).

    The file is mixed down and resampled once (soxr HQ). Clipping is measured on the file
    and reported in `meta["clipped_fraction"]`; by default more than 0.1 % clipped samples
    gives a warning, since MFCCs of loud passages are then distorted.
    """
    from pathlib import Path

    from .io import load_audio

    y, info = load_audio(path, sr, on_clipping=on_clipping)
    return Audio(samples=y, sr=sr, name=Path(path).stem, meta=info)


@node("audio.read_midi", version=1, output="song")
def read_midi(*, path: Annotated[str, InputFile("MIDI score (.mid)")],
              melody_track: Annotated[str | None, Param("melody track: its index or its name; empty picks the "
                                                        "most monophonic track with the highest mean pitch")] = None,
              ) -> SongInfo:
    """Song information from a MIDI score: tempo map, time signatures, melody notes, beat grid."""
    from .song import read_midi as _read

    track = int(melody_track) if melody_track is not None and melody_track.strip().isdigit() else (melody_track or None)
    return _read(path, track)


@node("audio.read_notes", version=1, output="song")
def read_notes(beats: SongInfo | None = None, *,
               path: Annotated[str, InputFile("notes CSV: onset, then pitch and duration or offset and pitch "
                                              "(vocadito / MedleyDB style), optional header")],
               layout: Annotated[Literal["auto", "onset,pitch,duration", "onset,offset,pitch", "onset,duration,pitch"],
                                 Param("column meaning; auto reads the header or the numbers")] = "auto",
               beats_per_bar: Annotated[int, Param("meter of the beat grid estimated from the onsets", ge=1)] = 4,
               ) -> SongInfo:
    """Song information from a notes CSV (an annotation of the sung notes); the beat grid from
    `beats` (e.g. audio.song_from_audio of the song) or, without it, tracked through the onsets."""
    from .song import read_notes_csv

    return read_notes_csv(path, layout=layout, beats=beats, beats_per_bar=beats_per_bar)


@node("audio.song_from_audio", version=2, output="song")
def song_from_audio(audio: Audio, voice: Audio | None = None, *,
                    beats_per_bar: Annotated[int, Param("meter to assume for the downbeats", ge=1)] = 4,
                    ) -> SongInfo:
    """Estimate song information from audio when there is no score (kagura.nodes.audio.beats, YIN melody).

    `audio` is the song (a mix or the accompaniment) for the beat grid; `voice`, when given,
    is the sung voice for the melody (default: `audio` itself).
    """
    from .song import song_from_audio as _est

    return _est(audio.samples, audio.sr, melody=None if voice is None else voice.samples,
                beats_per_bar=beats_per_bar, name=audio.name)


@node("audio.voice_features", version=1, output="features")
def voice_features(audio: Audio, *, fps: Annotated[float, Param("capture frame rate", gt=0)] = 30.0,
                   n_fft: Annotated[int, Param("analysis window (samples)", gt=0)] = 1024,
                   delta_width: Annotated[int, Param("Savitzky-Golay window of the deltas (odd)", ge=3)] = 9,
                   ) -> Track:
    """Voice features at the capture frame rate: 13 MFCC + deltas, power (dB) + deltas (42 channels)."""
    from .features import feature_names
    from .features import voice_features as _vf

    v = _vf(audio.samples, audio.sr, fps, n_fft=n_fft, delta_width=delta_width)
    return Track(fps=fps, channels=feature_names(), values=v, meta={"source": audio.name})


# --------------------------------------------------------------------------- live nodes
@node("audio.live_file", version=1, output="block")
class LiveFile:
    """Play an audio file in real time as the live loop's audio input (no sound card needed).

    Each tick outputs the block of samples that "arrived" during that frame, at `sr` Hz (the
    singing model's rate), as a dict (kagura.nodes.audio.stream): samples, sr, t0, index,
    wrap_at, end. The file is decoded before the loop starts. Without `loop` the tick after
    the last block ends the loop (StopLive), so a `--fast` run renders the whole file.
    """

    def __init__(self, *, path: Annotated[str, InputFile("audio file: WAV, FLAC, OGG or MP3 (for the demo, "
                                                         "`make demo` writes out/singing/demo/*.wav)")],
                 loop: Annotated[bool, Param("start over at the end instead of stopping the loop")] = False,
                 gain: Annotated[float, Param("linear gain applied to the samples", ge=0)] = 1.0,
                 sr: Annotated[int, Param("sample rate of the blocks (Hz): the model's, 24 kHz by default",
                                          gt=0)] = 24000):
        from pathlib import Path

        from .io import load_audio
        from .stream import BlockPlayer

        y, _ = load_audio(path, sr)
        self.path = path
        self.player = BlockPlayer(y, sr, loop=loop, gain=gain, name=Path(path).name)

    def tick(self, t: float, events: list) -> dict:
        from kagura.runner import StopLive

        if self.player.ended:
            raise StopLive(f"{self.player.name} played to its end ({self.player.duration:.2f} s)")
        return self.player.block(t)


@node("audio.live_input", version=1, output="block")
class LiveInput:
    """Audio blocks from a sound-card input (optional: needs the `sounddevice` package and PortAudio).

    Same block dict as audio.live_file. With no sounddevice, no PortAudio or no input device
    the loop does not start and says so (use audio.live_file to play a recording instead).
    """

    def __init__(self, *, device: Annotated[str | None, Param("input device name or index; empty: the default")] = None,
                 sr: Annotated[int, Param("sample rate (Hz): the model's, 24 kHz by default", gt=0)] = 24000):
        from .stream import open_input_device

        dev = int(device) if device is not None and str(device).strip().isdigit() else device
        self.input = open_input_device(dev, sr=sr)

    def tick(self, t: float, events: list) -> dict:
        return self.input.block(t)

    def close(self):
        self.input.close()
