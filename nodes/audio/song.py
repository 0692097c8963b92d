"""Song information of seed section 4.2.2: melody and beat, from a MIDI score or the song audio.

The seed takes the melody (the *score's* pitch, which may differ from the sung pitch: singers
anticipate and lag) and the beat count within the measure from an analysis service. Here
both come from a :class:`SongInfo`, which is read from a MIDI score (:func:`read_midi`) or
estimated from audio (:func:`song_from_audio`), and :func:`song_features` turns it into three
per-frame dimensions (NOTES.md section 2 leaves their choice to us):

1. ``melody_midi``: MIDI pitch of the score note sounding at the frame; in a rest, the
   pitch of the previous note (the next one before the first note), so the dimension
   stays defined in silent stretches.
2. ``beat_phase``: position within the measure in [0, 1), ``(beat index in the bar +
   fraction of the current beat) / beats per bar``; 0 is the downbeat. Extrapolated with
   the first/last beat period before/after the beat grid, so it is present in silence.
3. ``note_onset``: ``exp(-(t - t_onset) / tau)`` since the latest score note-on (0 before
   the first), which marks note starts the voice alone shows only after the fact.

Phrases (:func:`song_phrases`): runs of melody notes whose rests between them are shorter
than a gap (:data:`PHRASE_GAP_S`, a breath); with ``phrase_gap`` :func:`song_features` adds
three more dimensions (:data:`PHRASE_FEATURES`):

4. ``phrase_pos``: position within the current phrase, 0 at its first onset rising to 1 at
   its last offset; 0 in the rests between phrases. The song is known ahead (a score, or
   the whole recording analysed first), so the phrase's end is known at its start.
5. ``phrase_onset``: ``exp(-(t - t_start) / phrase_tau)`` since the latest phrase start
   (0 before the first).
6. ``phrase_rest``: ``exp(-(t - t_end) / phrase_tau)`` since the latest phrase end while in
   the rest after it, 0 inside a phrase: the breath.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kagura.runner.errors import InputError
from .pitch import notes_from_pitch, track_pitch

__all__ = ["SongInfo", "read_midi", "write_midi", "song_from_audio", "song_features",
           "SONG_FEATURES", "PHRASE_FEATURES", "PHRASE_GAP_S", "song_phrases", "melody_candidates", "read_notes_csv", "NOTE_LAYOUTS", "beats_from_onsets"]

SONG_FEATURES = ["melody_midi", "beat_phase", "note_onset"]
#: the phrase dimensions :func:`song_features` adds when given a ``phrase_gap``
PHRASE_FEATURES = ["phrase_pos", "phrase_onset", "phrase_rest"]
#: a rest at least this long between two notes ends a phrase (s): a breath; the rests inside
#: a sung phrase (consonants, note changes) are mostly under a tenth of a second
PHRASE_GAP_S = 0.3


@dataclass(eq=False)
class SongInfo:
    """Melody notes and beat grid of a song, in seconds.

    notes : np.ndarray [shape=(N, 3), float64]
        ``onset_s, offset_s, midi_pitch`` of the melody, sorted by onset, not overlapping.
    beats : np.ndarray [shape=(B,), float64]
        beat times.
    beat_in_bar : np.ndarray [shape=(B,), int64]
        index of each beat within its bar (0 = downbeat).
    beats_per_bar : np.ndarray [shape=(B,), int64]
        the bar length in beats at each beat (time signatures may change).
    """

    notes: np.ndarray
    beats: np.ndarray
    beat_in_bar: np.ndarray
    beats_per_bar: np.ndarray
    tempo_bpm: float
    duration: float
    source: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def downbeats(self) -> np.ndarray:
        """Times of the first beat of every bar [shape=(D,)]."""
        return self.beats[self.beat_in_bar == 0]

    def stretched(self, factor: float) -> "SongInfo":
        """The same song played `factor` times slower (every time multiplied by `factor`)."""
        notes = self.notes.copy()
        notes[:, :2] *= factor
        return SongInfo(notes, self.beats * factor, self.beat_in_bar.copy(), self.beats_per_bar.copy(),
                        self.tempo_bpm / factor, self.duration * factor, self.source,
                        {**self.meta, "stretch": factor})


# --------------------------------------------------------------------------- MIDI
def _meta_events(mid, kind):
    """(absolute tick, message) of every `kind` meta message in any track, in time order."""
    out = []
    for tr in mid.tracks:
        tick = 0
        for msg in tr:
            tick += msg.time
            if msg.type == kind:
                out.append((tick, msg))
    return sorted(out, key=lambda e: e[0])


def _tempo_map(mid):
    """[(tick, seconds_at_tick, us_per_beat)] from every track's set_tempo events."""
    events = [(tick, m.tempo) for tick, m in _meta_events(mid, "set_tempo")]
    segs, sec, last_tick, tempo = [(0, 0.0, 500000)], 0.0, 0, 500000
    for tick, t in events:
        sec += (tick - last_tick) * tempo / 1e6 / mid.ticks_per_beat
        last_tick, tempo = tick, t
        if segs[-1][0] == tick:
            segs[-1] = (tick, sec, t)
        else:
            segs.append((tick, sec, t))
    return segs


def _ticks_to_seconds(ticks, segs, tpb):
    ticks = np.asarray(ticks, dtype=np.float64)
    starts = np.array([s[0] for s in segs], dtype=np.float64)
    k = np.searchsorted(starts, ticks, side="right") - 1
    base = np.array([s[1] for s in segs])[k]
    tempo = np.array([s[2] for s in segs], dtype=np.float64)[k]
    return base + (ticks - starts[k]) * tempo / 1e6 / tpb


def melody_candidates(mid) -> list[dict]:
    """Note lists of every (track, channel) of a :class:`mido.MidiFile` that has notes.

    Channel 10 (index 9, General MIDI drums) is never a melody. Each candidate is a dict
    with ``track``, ``name``, ``channel``, ``notes`` (list of ``(on_tick, off_tick, pitch)``)
    and ``polyphony`` (fraction of note time overlapped by another note).
    """
    out = []
    for ti, tr in enumerate(mid.tracks):
        name = next((m.name for m in tr if m.type == "track_name"), "")
        tick, open_, notes = 0, {}, {}
        for msg in tr:
            tick += msg.time
            if msg.type not in ("note_on", "note_off") or msg.channel == 9:
                continue
            key = (msg.channel, msg.note)
            if msg.type == "note_on" and msg.velocity > 0:
                if key in open_:  # a re-strike closes the sounding note first
                    notes.setdefault(msg.channel, []).append((open_.pop(key), tick, msg.note))
                open_[key] = tick
            elif key in open_:
                notes.setdefault(msg.channel, []).append((open_.pop(key), tick, msg.note))
        for (ch, pitch), on in open_.items():  # notes never released end with the track
            notes.setdefault(ch, []).append((on, tick, pitch))
        for ch, ns in sorted(notes.items()):
            ns.sort()
            arr = np.array(ns, dtype=np.float64)
            total = float(np.sum(arr[:, 1] - arr[:, 0])) or 1.0
            overlap = float(np.sum(np.clip(arr[:-1, 1] - arr[1:, 0], 0, None))) if len(arr) > 1 else 0.0
            out.append({"track": ti, "name": name, "channel": ch, "notes": ns,
                        "polyphony": overlap / total})
    return out


def _skyline(notes):
    """Monophonic line from possibly overlapping notes: the highest sounding pitch wins."""
    notes = sorted(notes, key=lambda n: (n[0], -n[2]))
    out = []
    for on, off, p in notes:
        if out and on < out[-1][1]:
            if p > out[-1][2]:
                out[-1] = (out[-1][0], on, out[-1][2])
                if out[-1][1] <= out[-1][0]:
                    out.pop()
            else:
                continue
        out.append((on, off, p))
    return out


def read_midi(path, melody_track: int | str | None = None, *, tail_beats: int = 4) -> SongInfo:
    """Song information from a MIDI score (mido): tempo map, time signatures, melody track.

    Parameters
    ----------
    path : str or Path
    melody_track : int, str or None
        the melody's track index or track name. None picks the most monophonic of the
        tracks with notes, highest mean pitch breaking ties (a vocal line is usually the
        top, one-note-at-a-time part). A polyphonic melody is reduced to its skyline.
    tail_beats : int
        beats of the grid kept after the last note ends.

    Raises
    ------
    InputError
        unreadable file, no track with notes ("no melody track"), or a `melody_track`
        that does not exist or has no notes.
    """
    import mido

    path = Path(path)
    try:
        mid = mido.MidiFile(str(path))
    except Exception as exc:  # mido raises OSError/EOFError/ValueError/KeySignatureError
        raise InputError(f"{path}: cannot read MIDI file ({type(exc).__name__}: {exc})") from None
    if mid.type == 2:
        raise InputError(f"{path}: MIDI type 2 (independent sequences) is not supported")
    cands = melody_candidates(mid)
    names = [f"{i}:{(next((m.name for m in t if m.type == 'track_name'), '') or '-')}"
             for i, t in enumerate(mid.tracks)]
    if not cands:
        raise InputError(f"{path}: no melody track: none of the {len(mid.tracks)} tracks "
                         f"({', '.join(names)}) has note events outside the drum channel")
    if melody_track is None:
        pick = min(cands, key=lambda c: (round(c["polyphony"], 2),
                                         -np.mean([n[2] for n in c["notes"]])))
    else:
        key = "track" if isinstance(melody_track, int) else "name"
        match = [c for c in cands if c[key] == melody_track]
        if not match:
            raise InputError(f"{path}: melody track {melody_track!r} has no notes or does not "
                             f"exist; tracks: {', '.join(names)}")
        pick = max(match, key=lambda c: len(c["notes"]))
    segs = _tempo_map(mid)
    tpb = mid.ticks_per_beat
    line = _skyline(pick["notes"])
    ticks = np.array(line, dtype=np.float64)
    notes = np.column_stack([_ticks_to_seconds(ticks[:, 0], segs, tpb),
                             _ticks_to_seconds(ticks[:, 1], segs, tpb), ticks[:, 2]])

    # beat grid from the time signatures: a beat is one denominator note
    sigs = [(tick, m.numerator, m.denominator) for tick, m in _meta_events(mid, "time_signature")] or [(0, 4, 4)]
    if sigs[0][0] > 0:
        sigs.insert(0, (0, 4, 4))
    end_tick = ticks[:, 1].max()
    beat_ticks, in_bar, per_bar = [], [], []
    for si, (t0, num, den) in enumerate(sigs):
        t1 = sigs[si + 1][0] if si + 1 < len(sigs) else np.inf
        step = tpb * 4 / den
        t, b = float(t0), 0
        while t < t1 and t <= end_tick + tail_beats * step:
            beat_ticks.append(t)
            in_bar.append(b % num)
            per_bar.append(num)
            t += step
            b += 1
    beats = _ticks_to_seconds(beat_ticks, segs, tpb)
    periods = np.diff(beats)
    tempo = 60.0 / float(np.median(periods)) if len(periods) else 120.0
    return SongInfo(notes=notes, beats=beats, beat_in_bar=np.array(in_bar, dtype=np.int64),
                    beats_per_bar=np.array(per_bar, dtype=np.int64), tempo_bpm=tempo,
                    duration=float(max(notes[:, 1].max(), beats[-1])),
                    source=f"midi:{path.name} track {pick['track']} ({pick['name'] or '-'}) "
                           f"channel {pick['channel'] + 1}",
                    meta={"n_tracks": len(mid.tracks), "melody_polyphony": pick["polyphony"]})


def write_midi(song: SongInfo, path, *, ticks_per_beat: int = 480, velocity: int = 90,
               track_name: str = "melody") -> None:
    """Write `song` as a type-1 MIDI file: a conductor track (tempo, time signature) and the melody.

    The tempo is written as one value (the song's ``tempo_bpm``) and the beat grid is
    assumed regular; that is what kagura's demo scores are.
    """
    import mido

    mid = mido.MidiFile(type=1, ticks_per_beat=ticks_per_beat)
    us = int(round(60e6 / song.tempo_bpm))
    conductor = mido.MidiTrack([mido.MetaMessage("set_tempo", tempo=us, time=0),
                                mido.MetaMessage("time_signature", numerator=int(song.beats_per_bar[0]),
                                                 denominator=4, time=0)])
    t0 = float(song.beats[0]) if len(song.beats) else 0.0
    to_tick = lambda s: int(round((s - t0) * 1e6 / us * ticks_per_beat))  # noqa: E731
    events = []
    for on, off, p in song.notes:
        events.append((to_tick(on), 1, mido.Message("note_on", note=int(p), velocity=velocity)))
        events.append((to_tick(off), 0, mido.Message("note_off", note=int(p), velocity=0)))
    events.sort(key=lambda e: (e[0], e[1]))
    melody = mido.MidiTrack([mido.MetaMessage("track_name", name=track_name, time=0)])
    last = 0
    for tick, _, msg in events:
        melody.append(msg.copy(time=max(tick - last, 0)))
        last = max(tick, last)
    mid.tracks += [conductor, melody]
    mid.save(str(path))


# --------------------------------------------------------------------------- notes CSV
#: column layouts of a notes CSV: onset first, then ...
NOTE_LAYOUTS = ("onset,pitch,duration", "onset,offset,pitch", "onset,duration,pitch")
_HEADER = {"onset": ("onset", "start", "time", "begin"), "offset": ("offset", "end", "stop"),
           "duration": ("duration", "dur", "length"), "pitch": ("pitch", "midi", "note", "freq", "frequency",
                                                                 "hz", "f0")}


def _layout_from_header(cells):
    names = []
    for c in cells:
        c = c.strip().lower().split("(")[0].strip().replace(" ", "_")
        hit = next((k for k, alts in _HEADER.items() if any(c.startswith(a) for a in alts)), None)
        names.append(hit)
    return ",".join(n or "?" for n in names)


def read_notes_csv(path, *, layout: str = "auto", beats: "SongInfo | None" = None,
                   beats_per_bar: int = 4) -> SongInfo:
    """Song information from a notes CSV (one sung note a line), the common annotation format.

    Parameters
    ----------
    path : str or Path
        comma-separated numbers; an optional header line names the columns (onset/start,
        offset/end, duration, pitch/midi/freq/f0).
    layout : "auto" or one of :data:`NOTE_LAYOUTS`
        column meaning. ``auto`` reads the header, else decides from the numbers: a third
        column of short positive values is a duration (vocadito's and MedleyDB's
        ``onset, f0 in Hz, duration``), a second column after every onset is an offset.
        A pitch column is MIDI when every value is a whole number up to 127, else Hz
        (rounded to the nearest semitone: a score pitch).
    beats : SongInfo or None
        take the beat grid from this (e.g. :func:`song_from_audio` of the song); default:
        the grid beat tracking puts through the note onsets (:func:`beats_from_onsets`).
    beats_per_bar : int
        meter of the estimated grid (bar lines at the first beat).

    Raises
    ------
    InputError
        an unreadable file, a line that is not three numbers, a note that ends before it
        starts, onsets that go back in time, no note.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the notes CSV ({type(exc).__name__}: {exc})") from None
    rows, header, line_no = [], None, []
    for i, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = [c for c in line.replace(";", ",").replace("\t", ",").split(",")]
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            if header is None and not rows:
                header = _layout_from_header(cells)
                continue
            raise InputError(f"{path}: line {i}: expected numbers, got {line.strip()!r}") from None
        if len(vals) < 3 or not np.all(np.isfinite(vals[:3])):
            raise InputError(f"{path}: line {i}: a note needs 3 finite numbers (onset and two of offset, "
                             f"duration, pitch), got {line.strip()!r}")
        rows.append(vals[:3])
        line_no.append(i)
    if not rows:
        raise InputError(f"{path}: no note in the file")
    a = np.array(rows, dtype=np.float64)
    if layout == "auto":
        if header is not None and header in NOTE_LAYOUTS:
            layout = header
        elif np.all(a[:, 2] > 0) and np.all(a[:, 2] < 30) and np.all(a[:, 1] > 20):
            layout = "onset,pitch,duration"
        elif np.all(a[:, 1] > a[:, 0]):
            layout = "onset,offset,pitch"
        else:
            raise InputError(f"{path}: cannot tell the columns apart (header {header or 'none'}); "
                             f"give layout = one of {list(NOTE_LAYOUTS)}")
    if layout not in NOTE_LAYOUTS:
        raise InputError(f"{path}: layout {layout!r}: expected 'auto' or one of {list(NOTE_LAYOUTS)}")
    cols = layout.split(",")
    on = a[:, 0]
    pitch = a[:, cols.index("pitch")]
    if "duration" in cols:
        off = on + a[:, cols.index("duration")]
    else:
        off = a[:, cols.index("offset")]
    bad = np.flatnonzero(off <= on)
    if len(bad):
        raise InputError(f"{path}: line {line_no[int(bad[0])]}: the note ends at {off[bad[0]]:g} s, not after "
                         f"its onset {on[bad[0]]:g} s (layout {layout})")
    back = np.flatnonzero(np.diff(on) < 0)
    if len(back):
        raise InputError(f"{path}: line {line_no[int(back[0]) + 1]}: onset {on[back[0] + 1]:g} s is before the "
                         f"previous note's {on[back[0]]:g} s")
    if not (np.all(pitch == np.round(pitch)) and np.all((pitch >= 0) & (pitch <= 127))):
        if np.any(pitch <= 0):
            raise InputError(f"{path}: line {line_no[int(np.flatnonzero(pitch <= 0)[0])]}: pitch "
                             f"{pitch[pitch <= 0][0]:g} Hz")
        pitch = np.round(69.0 + 12.0 * np.log2(pitch / 440.0))
    off[:-1] = np.minimum(off[:-1], on[1:])       # SongInfo notes do not overlap
    notes = np.column_stack([on, off, pitch])
    duration = float(off.max())
    if beats is None:
        b = beats_from_onsets(on, duration)
        in_bar = np.arange(len(b)) % beats_per_bar
        per = np.full(len(b), beats_per_bar)
        src = "beats from the note onsets"
    else:
        b, in_bar, per = beats.beats, beats.beat_in_bar, beats.beats_per_bar
        src = f"beats from {beats.source}"
    tempo = 60.0 / float(np.median(np.diff(b))) if len(b) > 1 else 120.0
    return SongInfo(notes=notes, beats=np.asarray(b, dtype=np.float64), beat_in_bar=np.asarray(in_bar, np.int64),
                    beats_per_bar=np.asarray(per, np.int64), tempo_bpm=tempo, duration=duration,
                    source=f"notes:{path.name} ({layout}; {src})", meta={"layout": layout})


def beats_from_onsets(onsets, duration: float, *, rate: float = 100.0) -> np.ndarray:
    """A beat grid [shape=(B,)] through note onsets: librosa's beat tracker on an onset train.

    With too few onsets to track, a grid at the median inter-onset interval (at least
    0.3 s) from the first onset.
    """
    import librosa

    onsets = np.asarray(onsets, dtype=np.float64)
    n = int(np.ceil(duration * rate)) + 1
    env = np.zeros(n)
    env[np.clip(np.round(onsets * rate).astype(int), 0, n - 1)] = 1.0
    env = np.convolve(env, np.hanning(7), mode="same")
    beats = np.zeros(0)
    if len(onsets) >= 8:
        _, fr = librosa.beat.beat_track(onset_envelope=env, sr=int(rate), hop_length=1)
        beats = np.asarray(fr, dtype=np.float64) / rate
    if len(beats) < 4:
        step = max(float(np.median(np.diff(onsets))) if len(onsets) > 1 else 0.5, 0.3)
        beats = onsets[0] + step * np.arange(max(int((duration - onsets[0]) / step) + 1, 4))
    return beats


# --------------------------------------------------------------------------- audio analysis
def song_from_audio(y: np.ndarray, sr: int, *, melody: np.ndarray | None = None,
                    beats_per_bar: int = 4, fmin: float = 65.0, fmax: float = 1600.0,
                    min_note_s: float = 0.08, name: str = "audio") -> SongInfo:
    """Estimate melody notes and a beat grid from audio when there is no score.

    Beats come from :func:`kagura.nodes.audio.beats.track_beats` (independent of the file's
    sample rate), the melody from :func:`kagura.nodes.audio.pitch.track_pitch`.

    Parameters
    ----------
    y : np.ndarray [shape=(n,)]
        the song (mix or accompaniment) used for beat tracking.
    sr : int
    melody : np.ndarray [shape=(m,)] or None
        the sung voice at `sr`, for the melody (:func:`kagura.nodes.audio.pitch.track_pitch`,
        split into notes by :func:`~kagura.nodes.audio.pitch.notes_from_pitch`); default: `y`.
    beats_per_bar : int
        meter to assume. The downbeat is the beat phase (of `beats_per_bar`) with the
        strongest mean low-frequency (< 200 Hz) onset strength: a heuristic for music whose
        kick drum or bass marks the bar, wrong for music that does not.
    fmin, fmax : float
        the pitch search range (Hz); 1600 Hz reaches a soprano's G6.
    min_note_s : float
        shorter notes are dropped.

    Raises
    ------
    InputError
        fewer than 4 beats found, or no voiced frame for the melody.
    """
    from .beats import ANALYSIS_SR, HOP, analysis_signal, downbeat_phase, track_beats

    # one beat tracker for every caller (kagura.nodes.audio.beats): the same grid at any sample
    # rate, the competing tempo octave reported in meta["tempo"]; the signal is brought to the
    # analysis rate once for the beats and the downbeat
    x = analysis_signal(y, sr)
    try:
        tracked = track_beats(x, ANALYSIS_SR)
    except InputError as e:
        raise InputError(f"{name}: {e} to place the beat grid (give a MIDI score instead)") from None
    beats = tracked["beats"]
    phase = downbeat_phase(x, ANALYSIS_SR, beats, beats_per_bar)
    in_bar = (np.arange(len(beats)) - phase) % beats_per_bar
    env = tracked["envelope"]
    at_beats = env[np.clip(np.round(beats * ANALYSIS_SR / HOP).astype(int), 0, len(env) - 1)]
    # how far the onsets at the beats stand above a typical frame: a caller that needs a real
    # beat (motion.library's music) refuses a grid placed on noise or a steady tone
    contrast_db = float(at_beats.mean() - np.median(env))

    track = track_pitch(y if melody is None else melody, sr, fmin=fmin, fmax=fmax)
    if not track["voiced"].any():
        raise InputError(f"{name}: no voiced frame found for the melody")
    notes = notes_from_pitch(track, min_note_s=min_note_s)
    if not len(notes):
        raise InputError(f"{name}: no note longer than {min_note_s} s found for the melody")
    return SongInfo(notes=notes, beats=beats, beat_in_bar=in_bar.astype(np.int64),
                    beats_per_bar=np.full(len(beats), beats_per_bar, dtype=np.int64),
                    tempo_bpm=tracked["bpm"], duration=len(y) / sr, source=f"audio:{name}",
                    meta={"downbeat_phase": phase, "tempo": tracked["tempo"], "beat_tracker": "kagura.audio.beats",
                          "beat_contrast_db": contrast_db})


# --------------------------------------------------------------------------- features
def song_phrases(notes: np.ndarray, gap: float = PHRASE_GAP_S) -> np.ndarray:
    """Phrase boundaries from melody notes: notes separated by rests shorter than `gap` join.

    Parameters
    ----------
    notes : np.ndarray [shape=(N, >=2)]
        ``onset_s, offset_s, ...`` sorted by onset (:attr:`SongInfo.notes`).
    gap : float
        the shortest rest (s) that ends a phrase.

    Returns
    -------
    phrases : np.ndarray [shape=(P, 2), float64]
        ``start_s, end_s`` of each phrase (its first onset, its latest offset), in order.
    """
    notes = np.asarray(notes, dtype=np.float64)
    if not len(notes):
        return np.zeros((0, 2))
    end = np.maximum.accumulate(notes[:, 1])
    new = np.r_[True, notes[1:, 0] - end[:-1] >= gap]
    first = np.flatnonzero(new)
    last = np.r_[first[1:] - 1, len(notes) - 1]
    return np.c_[notes[first, 0], end[last]]


#: the last (notes, gap, phrases): the live predictor asks for one frame's features at a time, of
#: one song whose notes never change, and the phrases were most of that frame's song features
_LAST_PHRASES: tuple = (None, None, None)


def _phrase_features(song, t, gap, tau):
    global _LAST_PHRASES
    notes, last_gap, ph = _LAST_PHRASES
    if notes is not song.notes or last_gap != gap:
        ph = song_phrases(song.notes, gap)
        _LAST_PHRASES = (song.notes, gap, ph)
    out = np.zeros((len(t), 3))
    if not len(ph):
        return out
    k = np.searchsorted(ph[:, 0], t, side="right") - 1
    kc = np.clip(k, 0, None)
    s, e = ph[kc, 0], ph[kc, 1]
    inside = (k >= 0) & (t < e)
    out[:, 0] = np.where(inside, (t - s) / np.maximum(e - s, 1e-9), 0.0)
    out[:, 1] = np.where(k >= 0, np.exp(-np.clip(t - s, 0, None) / tau), 0.0)
    out[:, 2] = np.where((k >= 0) & ~inside, np.exp(-np.clip(t - e, 0, None) / tau), 0.0)
    return out


def song_features(song: SongInfo, n_frames: int, fps: float, *, onset_tau: float = 0.2,
                  start: float = 0.0, phrase_gap: float | None = None, phrase_tau: float = 0.5) -> np.ndarray:
    """The song dimensions per capture frame (module docstring): three, six with `phrase_gap`.

    Parameters
    ----------
    song : SongInfo
    n_frames : int
    fps : float
    onset_tau : float
        decay time (s) of the note-onset dimension.
    start : float
        song time of frame 0 (s).
    phrase_gap : float or None
        with a gap (s, :func:`song_phrases`), the :data:`PHRASE_FEATURES` follow.
    phrase_tau : float
        decay time (s) of the phrase onset and rest dimensions.

    Returns
    -------
    features : np.ndarray [shape=(n_frames, 3 or 6), float32]
        columns :data:`SONG_FEATURES` (+ :data:`PHRASE_FEATURES`).
    """
    t = start + np.arange(n_frames) / fps
    notes = song.notes
    out = np.zeros((n_frames, 3), dtype=np.float64)
    if len(notes):
        k = np.searchsorted(notes[:, 0], t, side="right") - 1
        out[:, 0] = notes[np.clip(k, 0, None), 2]
        since = t - notes[np.clip(k, 0, None), 0]
        out[:, 2] = np.where(k >= 0, np.exp(-np.clip(since, 0, None) / onset_tau), 0.0)
    b = song.beats
    if len(b) >= 2:
        k = np.clip(np.searchsorted(b, t, side="right") - 1, 0, len(b) - 2)
        period = b[k + 1] - b[k]
        k = np.where(t >= b[-1], len(b) - 1, k)
        period = np.where(t >= b[-1], b[-1] - b[-2], period)
        frac = (t - b[k]) / period                       # may exceed 1 or be negative outside the grid
        pos = song.beat_in_bar[k] + frac
        per = song.beats_per_bar[k]
        out[:, 1] = np.mod(pos, per) / per
    if phrase_gap is not None:
        out = np.concatenate([out, _phrase_features(song, t, float(phrase_gap), phrase_tau)], axis=1)
    return out.astype(np.float32)
