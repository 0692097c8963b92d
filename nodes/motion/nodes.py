"""Motion (DanceDJ) node declarations: thin typed wrappers over the domain modules."""
from __future__ import annotations

import json
from typing import Annotated, NamedTuple

import numpy as np

from kagura.runner import InputFile, OutputFile, Param, atomic_path, node, progress
from kagura.runner.types import File, Stage, Table
from kagura.nodes.core.types import MotionClip

from ..audio.types import Audio, SongInfo
from .demo import DanceStyle
from .library import song_music
from .types import MotionLibrary, TransitionTable


def _provenance() -> dict:
    from kagura.runner.progress import provenance

    return provenance()


@node("motion.read_bvh", version=1, output="clip")
def read_bvh(*, path: Annotated[str, InputFile("BVH file (any channel order, 3- and 6-channel joints)")],
             name: Annotated[str | None, Param("clip name (default: the file name)")] = None) -> MotionClip:
    """Read a BVH motion: Euler channels become parent-local quaternions once, at load.

    Channel layout, end sites and frame time are kept in `meta`, so motion.write_bvh writes the
    same layout back. Errors name the file and line (wrong channel count, truncated MOTION
    block, non-numeric values, zero frames).
    """
    from .bvh import read_bvh as _read

    return MotionClip(**_read(path, name))


@node("motion.write_bvh", version=1, output="file")
def write_bvh(clip: MotionClip, *, path: Annotated[str, OutputFile("BVH file to write")] = "motion.bvh") -> File:
    """Write a clip as BVH (the channel layout it was read with, else ZYX rotations)."""
    from .bvh import write_bvh as _write

    with atomic_path(path) as tmp:
        _write(clip, tmp)
    return File(path)


@node("motion.read_usd", version=1, output="clip")
def read_usd(*, path: Annotated[str, InputFile("USD stage with an animated UsdSkel Skeleton")],
             name: Annotated[str | None, Param("clip name (default: the file name)")] = None) -> MotionClip:
    """Read the first animated Skeleton of a stage as a clip (music from KaguraMusicAPI if present)."""
    from .usd_io import read_usd_motion

    return MotionClip(**read_usd_motion(path, name))


@node("motion.write_usd", version=1, output="stage")
def write_usd(clip: MotionClip, song: SongInfo | None = None, *,
              path: Annotated[str, OutputFile("USD stage to write (.usda or .usdc)")] = "dance.usda",
              body: Annotated[bool, Param("add a bone-proxy mesh skinned to the skeleton")] = True,
              meters_per_unit: Annotated[float, Param("the clip's unit in metres (BVH: centimetres)", gt=0)] = 0.01,
              ) -> Stage:
    """Write a dance as UsdSkel (SkelRoot, Skeleton, SkelAnimation, skinned body) with KaguraMusicAPI.

    The music is `song` when connected, else the clip's own `meta["music"]`.
    """
    from .usd_io import write_dance_usd

    write_dance_usd(path, clip, music=song_music(song), provenance=_provenance(), body=body,
                    meters_per_unit=meters_per_unit)
    return Stage(path)


class DemoDances(NamedTuple):
    clips: list[MotionClip]
    audio: list[Audio]


@node("motion.demo_dances", version=2)
def demo_dances(*, n_beats: Annotated[int, Param("beats per dance (8k + 1 loops seamlessly)", ge=8)] = 33,
                fps: Annotated[float, Param("frame rate", gt=0)] = 60.0,
                seed: Annotated[int, Param("timing jitter and sway phase", ge=0)] = 0,
                styles: Annotated[list[DanceStyle] | None, Param("subset of bounce, march, wave, clap, step_touch, robot")] = None,
                sr: Annotated[int, Param("music sample rate", gt=0)] = 22050,
                ) -> DemoDances:
    """Six procedural dances at known tempi (96-140 BPM) on a 21-joint humanoid, and a drum track for each.

    Each dance reaches a key pose on every beat and shares 8-beat phrases with two others;
    `meta["music"]` of each clip holds the true beats (the ground truth of the evaluation).
    Deterministic for a given seed.
    """
    from .demo import STYLES, demo_dance, drum_track

    clips, audio = [], []
    for s in styles or list(STYLES):
        d = demo_dance(s, n_beats=n_beats, fps=fps, seed=seed)
        clips.append(MotionClip(**d))
        dur = (len(d["rotations"]) - 1) / fps + 0.5
        y = drum_track(d["meta"]["music"]["beat_times"], dur, sr=sr, seed=seed)
        audio.append(Audio(samples=y, sr=sr, name=f"{s}_music", meta={"generator": "kagura demo drums"}))
    return DemoDances(clips=clips, audio=audio)


@node("motion.demo_music", version=2, output="audio")
def demo_music(*, bpm: Annotated[float, Param("tempo", gt=0)] = 120.0,
               n_beats: Annotated[int, Param("beats", ge=4)] = 96,
               lead_in_s: Annotated[float, Param("time of the first beat (s)", ge=0)] = 0.5,
               sr: Annotated[int, Param("sample rate", gt=0)] = 22050,
               seed: Annotated[int, Param("noise seed", ge=0)] = 0,
               path: Annotated[str | None, OutputFile("WAV file to write as well (optional)")] = None,
               ) -> Audio:
    """A drum track at a steady tempo: the music an offline demo set is mixed to."""
    from .demo import drum_track

    beats = lead_in_s + 60.0 / bpm * np.arange(n_beats)
    y = drum_track(beats, beats[-1] + 60.0 / bpm, sr=sr, seed=seed)
    meta = {"generator": "kagura demo drums", "bpm": bpm}
    if path:
        import soundfile as sf

        with atomic_path(path) as tmp:
            sf.write(str(tmp), y, sr, format="WAV")
        meta["path"] = str(path)
    return Audio(samples=y, sr=sr, name="set_music", meta=meta)


@node("motion.beat_track", version=2, output="songs")
def beat_track(audio: list[Audio], *,
               beats_per_bar: Annotated[int, Param("meter for the downbeats", ge=1)] = 4) -> list[SongInfo]:
    """Beat grid of each music track (kagura.nodes.audio.beats, via audio.song_from_audio's estimator)."""
    from .library import track_music

    return [track_music(a.samples, a.sr, name=a.name, beats_per_bar=beats_per_bar) for a in audio]


@node("motion.library", version=2, output="library")
def library(clips: list[MotionClip], songs: list[SongInfo] | None = None, *,
            fps: Annotated[float | None, Param("common frame rate (default: the first clip's)", gt=0)] = None,
            joint_map: Annotated[dict | None, Param("{clip joint: library joint} for clips on another skeleton")] = None,
            smooth_s: Annotated[float, Param("Weight Effort smoothing (s); 0.03-0.05 for noisy mocap", ge=0)] = 0.0,
            name: Annotated[str, Param("library name")] = "library",
            min_confidence: Annotated[float, Param("motion beats below this confidence fall back to the music's "
                                                   "beats, or to free play without music", ge=0, le=1)] = 0.6,
            feet: Annotated[list[str] | None, Param("foot joints (default: the skeleton profile's, else "
                                                    "names ending in 'foot')")] = None,
            ) -> MotionLibrary:
    """Put dances on one skeleton and frame rate; Weight Effort, motion beats and the E_beat curve of each.

    Each clip's music beats come from `songs` (same order as `clips`), else from the clip's
    metadata, else from its own motion (a tempo from Weight Effort's autocorrelation) when that
    is steady enough (`min_confidence`), else the clip plays free (cue points, no tempo). Music
    beats after a clip's last frame are dropped. `meta` says which was used. A clip on another
    skeleton is retargeted when skeleton profiles (nodes/motion/profiles) fit both rigs.
    """
    from .library import build_library

    music = None if songs is None else [song_music(s) for s in songs]
    return MotionLibrary(**build_library(clips, music, fps=fps, joint_map=joint_map, smooth_s=smooth_s, name=name,
                                       min_confidence=min_confidence, feet=feet))


@node("motion.transition_table", version=1, output="table")
def transition_table(library: MotionLibrary, *,
                     window_s: Annotated[float, Param("Kovar window length (s)", gt=0)] = 1.0 / 3.0,
                     samples: Annotated[int, Param("frames sampled per window", ge=1)] = 5,
                     percentile: Annotated[float, Param("distance percentile mapped to E_pose = 1", gt=0, le=100)] = 95.0,
                     ) -> TransitionTable:
    """E_pose (Kovar et al. 2002, closed-form yaw + floor alignment) for every ordered pair of beats of every pair of clips."""
    from .library import transition_table as _table

    done = progress.callback("point clouds", len(library.clips))
    return TransitionTable(**_table(library, window_s=window_s, samples=samples, percentile=percentile,
                                    on_progress=done))


@node("motion.offline_set", version=2, output="clip")
def offline_set(library: MotionLibrary, table: TransitionTable | None = None, song: SongInfo | None = None, *,
                set_file: Annotated[str | None, InputFile("set file: YAML actions (a MIDI recording: live.offline_set)")] = None,
                actions: Annotated[list[dict] | None, Param("the set's actions inline (same format as a set file's `actions`)")] = None,
                fps: Annotated[float | None, Param("output frame rate (default: the set's, else the library's)", gt=0)] = None,
                duration: Annotated[float | None, Param("seconds (default: the set's, else the music's)", gt=0)] = None,
                name: Annotated[str, Param("clip name")] = "mix",
                ) -> MotionClip:
    """Render a DJ set: timed mixer actions (play, sync, cue, crossfade ...) drive the two decks.

    The master clock follows `song`'s beat grid (the music the set is mixed to); `cue` with
    `target: best` asks the transition table for the best beat.
    """
    from kagura.runner.errors import InputError

    from .sets import inline_set, load_set, render_set_clip

    if (set_file is None) == (actions is None):
        raise InputError("motion.offline_set needs exactly one of set_file and actions")
    spec = load_set(set_file) if set_file else inline_set(actions)
    return render_set_clip(spec, library, table, song_music(song), fps=fps, duration=duration, name=name)


class Evaluation(NamedTuple):
    table: Table
    report: File


@node("motion.evaluate", version=3)
def evaluate(library: MotionLibrary, table: TransitionTable, *,
             n_trials: Annotated[int, Param("random transitions per method", ge=1)] = 200,
             fade_beats: Annotated[float, Param("crossfade length in beats", gt=0)] = 1.0,
             seed: Annotated[int, Param("trial seed", ge=0)] = 0,
             tolerance_s: Annotated[float, Param("beat F-measure window (s)", gt=0)] = 0.07,
             figures: Annotated[str, OutputFile("folder for the PNG figures")] = "figures",
             report: Annotated[str, OutputFile("JSON report")] = "dance_evaluation.json",
             ) -> Evaluation:
    """Beat accuracy, transition quality (E_trans vs E_pose only vs random) and the seed's figures 5.3-5.5.

    Prints the transition-quality table; the JSON report holds every number, the figures
    folder Weight Effort (fig. 5.3), the E_beat curve (fig. 5.4), the pose-similarity matrix
    (fig. 5.5) and an E_trans matrix.
    """
    from pathlib import Path

    from . import evaluate as ev

    beats = ev.beat_accuracy(library, tolerance_s)
    q = ev.transition_quality(library, table, n_trials=n_trials, fade_beats=fade_beats, seed=seed)
    q_nolock = ev.transition_quality(library, table, n_trials=n_trials, fade_beats=fade_beats, seed=seed, foot_lock=False)
    fig = Path(figures)
    fig.mkdir(parents=True, exist_ok=True)
    a = library.clips[0].name
    b = library.clips[1 % len(library.clips)].name
    for fname, draw in (("weight_effort.png", lambda p: ev.plot_weight_effort(library, a, p)),
                        ("e_beat.png", lambda p: ev.plot_beat_curve(library, a, p)),
                        ("pose_similarity.png", lambda p: ev.plot_pose_matrix(library, a, b, p)),
                        ("e_trans.png", lambda p: ev.plot_transition_matrix(library, table, a, b, p))):
        with atomic_path(fig / fname) as tmp:
            draw(tmp)
    rows = []
    for m, v in q["methods"].items():
        rows.append([m, v["pose_jump_mean"], v["pose_jump_std"], v["foot_slide_mean"], v["foot_slide_std"],
                     q_nolock["methods"][m]["foot_slide_mean"]])
    music_f = [r["music_beat_f"] for r in beats if "music_beat_f" in r]
    # a mean over no clips is no number: say there was no ground truth instead of "nan"
    beat_note = (f"Motion-beat F-measure (±{1000 * tolerance_s:.0f} ms) mean "
                 f"{np.mean([r['motion_beat_f'] for r in beats]):.3f} over {len(beats)} clip(s) with true beats"
                 if beats else "No clip has true beats (meta['music']): beat accuracy not measured")
    used = ev.beat_sources(library)
    used_note = "Beats used: " + ", ".join(
        f"{u['clip']} {u['beat_source']}" + (" (motion beats: the music's)" if u["beat_fallback"] == "music" else "")
        + (f" (confidence {u['beat_confidence']:.2f})" if u["beat_confidence"] is not None else "") for u in used)
    notes = (f"{q['n_trials']} transitions per method, crossfade {fade_beats:g} beat(s); source clips' own foot "
             f"sliding {q['source_foot_slide']:.2f} cm/s (contact below {q['contact_height']:.1f} cm). "
             + beat_note + (f"; music beat tracking F mean {np.mean(music_f):.3f}" if music_f else "") + ". " + used_note)
    tab = Table(title="DanceDJ transition quality (pose jump in cm, foot sliding in cm/s)",
                columns=["picked by", "pose jump", "pose jump std", "foot slide", "foot slide std", "slide, no foot lock"],
                rows=rows, notes=notes)
    doc = {"beat_accuracy": beats, "beats_used": used, "transition_quality": {k: v for k, v in q.items() if k != "trials"},
           "transition_quality_no_foot_lock": {k: v for k, v in q_nolock.items() if k != "trials"},
           "figures": sorted(str(p) for p in fig.glob("*.png"))}
    with atomic_path(report) as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=1))
    return Evaluation(table=tab, report=File(report))


# ---------------------------------------------------------------------------- live nodes
# (seed section 5.5: the mixer under `kagura live`; domain code in motion/live.py)

@node("motion.live_mixer", version=1, output="frame")
class LiveMixerNode:
    """The DanceDJ mixer, live: applies the controller's actions each frame and advances one frame.

    Output `frame` (a dict) is what the three-column view draws: the mix and both decks'
    joint positions in metres (Y up), each deck's clip, beat, tempo, PLAY/SYNC state,
    crossfader weight and E_trans timeline against the other deck, the master clock, the
    best CUE beat of each deck, this frame's applied actions and rejected ones (a bad
    action is shown and counted, never fatal). The master clock follows `song`'s beat grid
    when connected (as motion.offline_set does), else `bpm`, else the first clip's tempo.
    """

    def __init__(self, *,
                 decks: Annotated[dict | None, Param("clips loaded at the start, e.g. {A: bounce, B: wave} (default: clip 0 on A)")] = None,
                 actions: Annotated[list[dict] | None, Param("more actions applied at the start, e.g. [{do: play, deck: A}]")] = None,
                 bpm: Annotated[float | None, Param("master tempo when no song is connected", gt=0)] = None,
                 meters_per_unit: Annotated[float, Param("the library's unit in metres (demo/BVH: cm)", gt=0)] = 0.01,
                 fps: Annotated[float, Param("the mixer frame rate: the loop runs at it (kagura live --fps) or a divisor", gt=0)] = 60.0):
        self.params = dict(decks=decks, actions=actions, bpm=bpm, meters_per_unit=meters_per_unit, fps=fps)
        self.mixer = None

    def tick(self, t: float, events: list, library: MotionLibrary, actions: list,
             table: TransitionTable | None = None, song: SongInfo | None = None) -> dict:
        if self.mixer is None:
            from .live import LiveMixer

            self.mixer = LiveMixer(library, table, music=song_music(song), **self.params)
        return self.mixer.step(t, actions or [])


class LiveRecording(NamedTuple):
    stage: Stage
    clip: MotionClip


@node("motion.record_live", version=1)
class RecordLive:
    """Record a live mix: a UsdSkel stage of the audience's dance, and the set file of the actions.

    On close the recorded poses go through the same writer as motion.write_usd (the `clip`
    output holds them exactly, e.g. for motion.write_bvh after the loop); the set file
    (YAML, `kagura_set: 1`, actions stamped with their frame times) renders with
    motion.offline_set to the same poses (to 1e-9 in --fast runs).
    """

    def __init__(self, *,
                 path: Annotated[str, OutputFile("USD stage to write (.usda or .usdc)")] = "live_set.usda",
                 set_path: Annotated[str | None, OutputFile("set file of the applied actions (YAML)")] = None,
                 body: Annotated[bool, Param("add a bone-proxy mesh skinned to the skeleton")] = True,
                 meters_per_unit: Annotated[float, Param("the clip's unit in metres", gt=0)] = 0.01,
                 name: Annotated[str, Param("clip name")] = "live_set"):
        from .live import LiveRecorder

        self.rec = LiveRecorder()
        self.path, self.set_path, self.body, self.mpu, self.name = path, set_path, body, meters_per_unit, name
        self.library = self.song = None

    def tick(self, t: float, events: list, frame: dict, library: MotionLibrary,
             song: SongInfo | None = None) -> LiveRecording:
        self.library, self.song = library, song
        self.rec.add(frame)
        return {"stage": None, "clip": None}  # written once, on close

    def close(self) -> dict | None:
        if self.library is None:
            return None  # the loop stopped before the first frame: nothing to write
        from pathlib import Path

        import yaml

        from .usd_io import write_dance_usd

        root, rot = self.rec.arrays()
        skel = self.library.clips[0]
        music = song_music(self.song)
        clip = MotionClip(name=self.name, joint_names=list(skel.joint_names), parents=np.asarray(skel.parents),
                          offsets=np.asarray(skel.offsets), root_translation=root, rotations=rot,
                          fps=float(self.rec.fps or 60.0),
                          meta={"music": music, "end_sites": (skel.meta or {}).get("end_sites", {})})
        write_dance_usd(self.path, clip, music=music, provenance=_provenance(), body=self.body,
                        meters_per_unit=self.mpu)
        if self.set_path:
            doc = self.rec.set_document(name=self.name)
            with atomic_path(self.set_path) as tmp:
                # YAML, not JSON: PyYAML (which reads set files) takes JSON's 1e-05 for a string
                Path(tmp).write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
        return {"stage": Stage(self.path), "clip": clip}
