"""kagura's music beats against librosa's tracker on every real excerpt in ../shared/data/audio
(skipped without it): the annotated ones by F-measure (70 ms window, mir_eval), the songs
without annotations by the tempo at three sample rates.

Run as a script for the table in docs/dance_dj.md ("Music beats"):
``.venv/bin/python tests/audio/test_beats_real.py [--json PATH]``.
"""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

AUDIO = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "audio"
RATES = (22050, 44100, 48000)
SONGS = ("Kevin_MacLeod_-_Vibe_Ace.ogg", "Karissa_Hobbs_-_Lets_Go_Fishin.ogg")


def annotated():
    """{name: (path, beat times [shape=(B,)], annotated tempi (BPM))} of the excerpts present."""
    out = {}
    gs = AUDIO / "beats" / "guitarset" / "00_BN1-129-Eb_comp_mic.wav"
    if gs.is_file():
        doc = json.loads(gs.with_name("00_BN1-129-Eb_comp.jams").read_text())
        truth = np.array([o["time"] for a in doc["annotations"] if a["namespace"] == "beat_position"
                          for o in a["data"]])
        out["guitarset_bn1_129"] = (gs, truth, (60.0 / np.diff(truth).mean(),))
    mm = AUDIO / "beats" / "madmom_sample" / "sample.wav"
    if mm.is_file():
        # "tempo1 tempo2 weight-of-tempo1" after comment lines, blanks and tabs mixed
        lines = mm.with_suffix(".tempo").read_text().splitlines()
        tempo = [ln.split() for ln in lines if ln.strip() and ln[0] != "#"][0]
        beats = np.loadtxt(mm.with_suffix(".beats"))[:, 0]
        out["madmom_sample"] = (mm, beats, (float(tempo[0]), float(tempo[1])))
    return out


def _at(y, sr, r):
    import librosa

    return librosa.resample(y, orig_sr=sr, target_sr=r, res_type="soxr_hq") if r != sr else y


def figures() -> dict:
    """Every figure of the table, as one flat dict (empty without ../shared)."""
    import librosa
    import mir_eval

    from kagura.nodes.audio.beats import track_beats

    out = {}
    for name, (path, truth, tempi) in annotated().items():
        y, sr = librosa.load(path, sr=None)
        r = track_beats(y, sr)
        b = r["beats"]
        out[f"{name}_kagura_f_measure"] = round(float(mir_eval.beat.f_measure(truth, b)), 3)
        out[f"{name}_kagura_bpm"] = round(r["bpm"], 2)
        out[f"{name}_kagura_tempo_error_pct"] = round(100 * min(abs(r["bpm"] / t - 1) for t in tempi), 2)
        out[f"{name}_kagura_bass_shift"] = bool(r["phase"]["shift"])
        out[f"{name}_kagura_bass_ratio"] = round(r["phase"]["bass_ratio"], 3)
        # a diagnostic, not a method: the same grid half a period later (scores the phase alone)
        half = np.concatenate([b[:-1] + np.diff(b) / 2.0, b[-1:] + (b[-1] - b[-2]) / 2.0])
        out[f"{name}_kagura_half_period_later_f_measure"] = round(float(mir_eval.beat.f_measure(truth, half)), 3)
        for rate in (sr, 22050):
            tempo, lb = librosa.beat.beat_track(y=_at(y, sr, rate), sr=rate, units="time")
            key = f"{name}_librosa_{rate}hz"
            out[f"{key}_f_measure"] = round(float(mir_eval.beat.f_measure(truth, lb)), 3)
            out[f"{key}_bpm"] = round(float(np.atleast_1d(tempo)[0]), 2)
        out[f"{name}_annotated_bpm"] = "/".join(f"{t:g}" for t in np.round(tempi, 2))
    for song in SONGS:
        p = AUDIO / song
        if not p.is_file():
            continue
        y, sr = librosa.load(p, sr=None)
        key = song.split("_-_")[1].split(".")[0].lower()
        ours, theirs = [], []
        for rate in RATES:
            x = _at(y, sr, rate)
            r = track_beats(x, rate)
            ours.append(r["bpm"])
            theirs.append(float(np.atleast_1d(librosa.beat.beat_track(y=x, sr=rate)[0])[0]))
        out[f"{key}_kagura_bpm_at_rates"] = "/".join(f"{t:.2f}" for t in ours)
        out[f"{key}_kagura_tempo_ratio_across_rates"] = round(max(ours) / min(ours), 6)
        out[f"{key}_kagura_octave_bpm"] = round(r["tempo"]["octave_bpm"], 2)
        out[f"{key}_kagura_bass_shift"] = bool(r["phase"]["shift"])
        out[f"{key}_librosa_bpm_at_rates"] = "/".join(f"{t:.2f}" for t in theirs)
        out[f"{key}_librosa_tempo_ratio_across_rates"] = round(max(theirs) / min(theirs), 6)
    return out


def _shared():
    if not annotated():
        pytest.skip("needs ../shared/data/audio/beats (the project's real-data folder)")


def test_madmom_sample_against_librosa():
    """On the 2.8 s madmom sample, kagura's tempo is an annotated one and its F-measure is at
    least librosa's at either rate (madmom's own RNN+DBN: F 0.67 at the double tempo)."""
    _shared()
    import librosa
    import mir_eval

    from kagura.nodes.audio.beats import track_beats

    path, truth, tempi = annotated()["madmom_sample"]
    y, sr = librosa.load(path, sr=None)
    r = track_beats(y, sr)
    assert min(abs(r["bpm"] / t - 1) for t in tempi) < 0.04, r["bpm"]
    f = mir_eval.beat.f_measure(truth, r["beats"])
    for rate in (sr, 22050):
        lb = librosa.beat.beat_track(y=_at(y, sr, rate), sr=rate, units="time")[1]
        assert f >= mir_eval.beat.f_measure(truth, lb), rate


def test_guitarset_grid_is_regular_at_the_annotated_tempo():
    """The phase is wrong on the bossa-nova excerpt (strict xfail in tests/motion), but the grid
    itself is the click's: moved half a period it scores F >= 0.95, so only the phase is missed."""
    _shared()
    import librosa
    import mir_eval

    from kagura.nodes.audio.beats import track_beats

    path, truth, _ = annotated()["guitarset_bn1_129"]
    y, sr = librosa.load(path, sr=None)
    b = track_beats(y, sr)["beats"]
    half = b[:-1] + np.diff(b) / 2.0
    assert mir_eval.beat.f_measure(truth, half) >= 0.95


def main(argv):
    figs = figures()
    if not figs:
        print("no ../shared/data/audio: nothing to measure")
        return
    width = max(len(k) for k in figs)
    for k, v in figs.items():
        print(f"{k:<{width}}  {v}")
    if "--json" in argv:
        Path(argv[argv.index("--json") + 1]).write_text(json.dumps(figs, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
