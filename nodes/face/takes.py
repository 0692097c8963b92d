"""A singer's own takes from files: voice recordings, their face captures and song information.

A take is a voice file (WAV, FLAC, OGG, MP3) with a face capture beside it of the same stem:
``<stem>.csv`` or ``<stem>_livelinkface.csv`` (Live Link Face or named weights), or
``<stem>.usd[a|c]``. Its song information comes from ``<stem>.mid`` (a MIDI score),
``<stem>_notes.csv`` (a notes annotation, :func:`kagura.nodes.audio.song.read_notes_csv`) or
the voice itself (:func:`kagura.nodes.audio.song.song_from_audio`), in that order under
``song="auto"``. A folder stands for every voice file in it that has a capture.

When the music the singer sang to is beside the voice (``<stem>_accompaniment.<ext>`` or
``<stem>_backing.<ext>``), the beat and downbeat come from it rather than from the voice: an
a-cappella voice carries a weak beat, the band's drums and bass a strong one (the melody is
still the voice's).
"""
from __future__ import annotations

from pathlib import Path

from kagura.runner.errors import InputError

__all__ = ["find_takes", "load_take", "AUDIO_SUFFIXES"]

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3")
_CAPTURE = ("{}.csv", "{}_livelinkface.csv", "{}.usda", "{}.usdc", "{}.usd")
_SONG = {"midi": ("{}.mid", "{}.midi"), "notes": ("{}_notes.csv",)}
_BACKING = tuple(f"{{}}_{kind}{ext}" for kind in ("accompaniment", "backing") for ext in AUDIO_SUFFIXES)


def _beside(voice: Path, patterns) -> Path | None:
    return next((voice.parent / p.format(voice.stem) for p in patterns
                 if (voice.parent / p.format(voice.stem)).is_file()), None)


def find_takes(paths) -> list[dict]:
    """The takes named by voice files and folders: ``{"voice", "capture", "midi", "notes",
    "accompaniment"}`` paths
    (None where absent), in the order given, a folder's sorted by name.

    Raises
    ------
    InputError
        a path that does not exist, a voice file without a capture, a folder without a take.
    """
    out = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            voices = sorted(f for f in p.iterdir() if f.suffix.lower() in AUDIO_SUFFIXES and _beside(f, _CAPTURE))
            if not voices:
                raise InputError(f"{p}: no take in the folder (a voice file with a capture beside it: "
                                 f"{', '.join(c.format('<stem>') for c in _CAPTURE)})")
        elif p.is_file():
            if p.suffix.lower() not in AUDIO_SUFFIXES:
                raise InputError(f"{p}: not a voice file ({', '.join(AUDIO_SUFFIXES)}); give the recording, its "
                                 f"capture is found beside it")
            voices = [p]
        else:
            raise InputError(f"{p}: no such file or folder")
        for v in voices:
            cap = _beside(v, _CAPTURE)
            if cap is None:
                raise InputError(f"{v}: no face capture beside it (looked for "
                                 f"{', '.join(c.format(v.stem) for c in _CAPTURE)})")
            out.append({"voice": v, "capture": cap, "midi": _beside(v, _SONG["midi"]),
                        "notes": _beside(v, _SONG["notes"]), "accompaniment": _beside(v, _BACKING)})
    return out


def load_take(entry: dict, *, song: str = "auto", sr: int = 24000, singer: str = "",
              max_mismatch_s: float = 0.5):
    """A checked :class:`~kagura.nodes.face.singing.SingingTake` from :func:`find_takes`' entry.

    `song`: ``auto`` (the MIDI score, else the notes CSV, else the voice), ``midi``,
    ``notes`` (an error when the file is missing) or ``audio``.
    """
    from ..audio.io import load_audio
    from ..audio.song import read_midi, read_notes_csv, song_from_audio
    from .capture import read_capture
    from .singing import SingingTake, check_take

    voice = entry["voice"]
    y, info = load_audio(voice, sr)
    kind = song
    if song == "auto":
        kind = "midi" if entry["midi"] else "notes" if entry["notes"] else "audio"
    if kind in ("midi", "notes") and entry[kind] is None:
        raise InputError(f"{voice}: song={song} but there is no "
                         f"{' or '.join(p.format(voice.stem) for p in _SONG[kind])} beside it")
    backing = entry.get("accompaniment")
    if kind != "midi":
        # the beat grid from the music when it is there, else from the voice; the melody is the voice's
        music, music_name = (load_audio(backing, sr)[0], backing.name) if backing else (y, voice.name)
        heard = song_from_audio(music, sr, melody=y, name=music_name)
    if kind == "midi":
        info_song = read_midi(entry["midi"])
    elif kind == "notes":
        info_song = read_notes_csv(entry["notes"], beats=heard)
    else:
        info_song = heard
    fps, channels, values, meta = read_capture(entry["capture"])
    tk = SingingTake(name=voice.stem, audio=y, sr=sr, fps=fps, channels=list(channels), capture=values,
                     song=info_song, singer=singer, meta={"song": info_song.source, "capture": str(entry["capture"]),
                                                          "beats_from": str(backing) if backing and kind != "midi"
                                                          else "midi" if kind == "midi" else str(voice),
                                                          **{k: v for k, v in meta.items() if k != "dropped"}})
    n = check_take(tk, max_mismatch_s=max_mismatch_s)
    tk.capture = tk.capture[:n]
    return tk
