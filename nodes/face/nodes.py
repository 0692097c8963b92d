"""Face node declarations: captures, singing takes, the singing-face model, its evaluation, USD output."""
from __future__ import annotations

import json
from typing import Annotated, Literal, NamedTuple

from kagura.runner import InputFile, OutputFile, Param, atomic_path, node, progress
from kagura.runner.errors import InputError
from kagura.runner.types import File, Stage, Table
from kagura.nodes.core.types import Mesh, Model, Rig, Track

from ..audio.types import Audio, SongInfo
from .types import SingerDataset, SingingTake


def _provenance() -> dict | None:
    try:
        from kagura.runner import provenance
    except ImportError:  # an older runner: stages go out without provenance
        return None
    return provenance()


@node("face.read_capture", version=1, output="capture")
def read_capture(*, path: Annotated[str, InputFile("Live Link Face CSV, CSV of named weights with a time "
                                                   "column, or USD with a SkelAnimation")],
                 format: Annotated[Literal["auto", "livelinkface", "csv", "usd"], Param("file format")] = "auto",
                 fps: Annotated[float | None, Param("capture rate; empty infers it from the file", gt=0)] = None,
                 ) -> Track:
    """Read a facial capture into a Track of ARKit-named channels (head and eye angles in degrees).

    Live Link Face columns are mapped by header name, dropped frames are filled by linear
    interpolation and reported in `meta["dropped"]`; missing columns, NaNs and timecodes
    that do not increase are errors that name the line and column.
    """
    from .capture import read_capture as _read

    kw = {} if fps is None or format == "usd" else {"fps": fps}
    rate, channels, values, meta = _read(path, fmt=format, **kw)
    return Track(fps=rate, channels=channels, values=values, meta=meta)


@node("face.make_take", version=1, output="take")
def make_take(audio: Audio, capture: Track, song: SongInfo, *,
              name: Annotated[str, Param("take name (appears in tables and provenance)")] = "take",
              singer: Annotated[str, Param("singer name")] = "",
              max_mismatch_s: Annotated[float, Param("largest accepted difference between audio and capture "
                                                     "lengths (s); the longer one is cut", ge=0)] = 0.5,
              ) -> SingingTake:
    """Put a voice, its face capture and its song together as one training/test take (checked)."""
    from .singing import SingingTake as _Take
    from .singing import check_take

    tk = _Take(name=name, audio=audio.samples, sr=audio.sr, fps=capture.fps, channels=list(capture.channels),
               capture=capture.values, song=song, singer=singer, meta={"song": song.source, **capture.meta})
    n = check_take(tk, max_mismatch_s=max_mismatch_s)
    tk.capture = tk.capture[:n]
    return tk


@node("face.read_takes", version=1, output="takes")
def read_takes(*, paths: Annotated[list[str], InputFile("voice files or folders of them; each voice's face capture "
                                                    "(<stem>.csv, <stem>_livelinkface.csv, <stem>.usda) lies "
                                                    "beside it")],
               song: Annotated[Literal["auto", "midi", "notes", "audio"],
                               Param("song information: auto takes <stem>.mid, else <stem>_notes.csv, else the "
                                     "voice itself")] = "auto",
               singer: Annotated[str, Param("singer name")] = "",
               sr: Annotated[int, Param("analysis sample rate (Hz)", gt=0)] = 24000,
               max_mismatch_s: Annotated[float, Param("largest accepted difference between audio and capture "
                                                      "lengths (s); the longer one is cut", ge=0)] = 0.5,
               ) -> list[SingingTake]:
    """One singer's takes from files, for training on several songs at once (a folder or a list).

    Each take is a voice recording, its face capture of the same stem and song information
    from a MIDI score, a notes CSV or the audio (kagura.nodes.face.takes); every take is
    checked as face.make_take checks one.
    """
    from .takes import find_takes, load_take

    if not paths:
        raise InputError("paths: give at least one voice file or folder")
    return [load_take(e, song=song, sr=sr, singer=singer, max_mismatch_s=max_mismatch_s)
            for e in progress(find_takes(paths), desc="takes")]


@node("face.demo_singers", version=1, output="dataset")
def demo_singers(*, seed: Annotated[int, Param("seed of every random choice", ge=0)] = 0,
                 fps: Annotated[float, Param("capture frame rate", gt=0)] = 30.0,
                 tempo_test: Annotated[bool, Param("also make each singer's last song 20 % faster")] = True,
                 ) -> SingerDataset:
    """The synthetic singer data set: 3 singers x 2 songs, voices and ground-truth captures (seeded).

    Each singer has their own voice, timing habits and face rules (brows with pitch, nods on
    downbeats, eyes closed on long high notes ...); see kagura.nodes.face.synthetic.
    """
    from .synthetic import SINGERS, SONGS, demo_takes

    takes = demo_takes(seed=seed, fps=fps, tempo_test=tempo_test)
    return SingerDataset(takes=takes, meta={"seed": seed, "fps": fps, "singers": list(SINGERS),
                                            "songs": list(SONGS), "rules": {k: v["rules"] for k, v in SINGERS.items()}})


@node("face.export_dataset", version=1, output="manifest")
def export_dataset(dataset: SingerDataset, *,
                   path: Annotated[str, OutputFile("manifest JSON; WAV, MIDI and Live Link Face CSV files go beside it")],
                   ) -> File:
    """Write every take as files a user would bring: voice WAV, score MIDI, Live Link Face CSV.

    Also writes each song's drum-and-bass backing (WAV) for the song-from-audio path.
    """
    from pathlib import Path

    import soundfile as sf

    from ..audio.song import write_midi
    from .capture import write_livelink_csv
    from .synthetic import make_accompaniment

    folder = Path(path).parent
    entries, scores = [], {}
    for tk in progress(dataset.takes, desc="takes"):
        song = tk.meta.get("song", tk.name)
        files = {"voice": f"{tk.name}.wav", "capture": f"{tk.name}_livelinkface.csv", "score": f"{song}.mid",
                 "backing": f"{song}_backing.wav"}
        with atomic_path(folder / files["voice"]) as tmp:
            sf.write(str(tmp), tk.audio, tk.sr, subtype="PCM_16", format="WAV")
        with atomic_path(folder / files["capture"]) as tmp:
            write_livelink_csv(tmp, tk.channels, tk.capture, tk.fps)
        if song not in scores:
            with atomic_path(folder / files["score"]) as tmp:
                write_midi(tk.song, tmp)
            with atomic_path(folder / files["backing"]) as tmp:
                sf.write(str(tmp), make_accompaniment(tk.song, sr=tk.sr), tk.sr, subtype="PCM_16", format="WAV")
            scores[song] = files["score"]
        entries.append({"take": tk.name, "singer": tk.singer, "song": song, "fps": tk.fps, **files})
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps({"takes": entries, "meta": dataset.meta}, indent=1))
    return File(path)


@node("face.select_takes", version=1, output="takes")
def select_takes(dataset: SingerDataset, *,
                 singers: Annotated[list[str], Param("singer names; empty: every singer of the data set")],
                 songs: Annotated[list[str], Param("songs to take of each of them")]) -> list[SingingTake]:
    """Pick takes of the given singers and songs from a data set."""
    names = singers or sorted({t.singer for t in dataset.takes})
    try:
        return [dataset.get(who, s) for who in names for s in songs]
    except KeyError as exc:
        raise InputError(str(exc.args[0])) from None


@node("face.train_singing", version=2, output="model")
def train_singing(takes: list[SingingTake], mouth_takes: list[SingingTake] | None = None, *,
                  inputs: Annotated[list[Literal["sing", "song", "mouth"]],
                                    Param("input groups (Table 4.1's ablation); 'mouth' needs 'sing'")] =
                  ["sing", "song", "mouth"],  # noqa: B006 (a parameter default, never mutated)
                  nmf_k: Annotated[int | None, Param("NMF components of the outputs; empty: no compression", ge=1)] = 7,
                  look_back_s: Annotated[float, Param("LSTM look-back window (s; the seed's 20 frames at "
                                                      "30 fps = 0.667 s), the same at any capture rate", gt=0)]
                  = 20 / 30,
                  hidden: Annotated[int, Param("LSTM hidden size", ge=1)] = 64,
                  layers: Annotated[int, Param("LSTM layers", ge=1)] = 3,
                  batch: Annotated[int, Param("batch size", ge=1)] = 200,
                  epochs: Annotated[int, Param("training epochs: the most run (held_out), or all of them "
                                               "(seed: 200)", ge=1)] = 200,
                  recipe: Annotated[Literal["held_out", "seed"],
                                    Param("held_out: early stopping on the last `held_out` part of each take and "
                                          "outputs shrunk towards the mean where they do not help; seed: "
                                          "exactly `epochs` epochs on every frame")] = "held_out",
                  held_out: Annotated[float, Param("part of each take held out for early stopping", gt=0, lt=1)] = 0.2,
                  patience: Annotated[int, Param("epochs without a better held-out loss before stopping",
                                                 ge=1)] = 20,
                  lr: Annotated[float, Param("Adam learning rate", gt=0)] = 1e-3,
                  weight_decay: Annotated[float, Param("Adam L2 weight penalty", ge=0)] = 0.0,
                  seed: Annotated[int, Param("seed of initialisation and batch order", ge=0)] = 0,
                  threads: Annotated[int | Literal["auto"], Param("torch CPU threads; auto: half the CPUs, "
                                                                  "1 to 4")] = "auto",
                  min_duration: Annotated[float, Param("shortest take accepted for training (s)", ge=0)] = 2.0,
                  want_duration: Annotated[float, Param("training data (s) below which a warning says the "
                                                        "model wants more", ge=0)] = 60.0,
                  base: Annotated[Literal["lstm", "ridge"],
                                  Param("lstm: the network predicts the face alone (the seed's model); ridge: it "
                                        "corrects a ridge regression on the same inputs")] = "lstm",
                  look_ahead_s: Annotated[float | None, Param("most the model looks past a frame (s, beyond half an "
                                                              "analysis window): 0 is causal, for live graphs "
                                                              "(21 ms latency at 24 kHz); empty: the seed's "
                                                              "centred deltas (4 frames, 155 ms at 30 fps)",
                                                              ge=0)] = None,
                  mode: Annotated[Literal["stateful", "windowed"],
                                  Param("stateful: truncated backpropagation through whole takes, one LSTM step a "
                                        "frame live (the default: 3-4x faster to train, 20x cheaper to stream); "
                                        "windowed: the seed's overlapping look-back windows")] = "stateful",
                  phrase_gap: Annotated[float | None, Param("rest (s) that ends a phrase for the phrase inputs "
                                                            "(position in the phrase, since its start, the "
                                                            "breath); empty: the seed's three song inputs",
                                                            gt=0)] = 0.3,
                  skip: Annotated[bool | None, Param("a linear skip path beside the LSTM on stacked inputs (t, "
                                                     "t-2, t-4), started at their ridge fit, refitted on every "
                                                     "frame for the epochs the held-out end chose; empty: on "
                                                     "for a stateful network without the ridge base")] = None,
                  ) -> Model:
    """Train the singing-face model (seed ch. 4): mouth model, normalisers, NMF basis and LSTM.

    `mouth_takes` (optional) are more takes, of other singers or songs, for the audio-to-mouth
    model only (the seed's VisemeNet was trained on other people's speech).

    Deterministic on the CPU for a given seed and thread count. The Model holds the
    min-max ranges (fitted on these takes only), the NMF basis, the mouth model, the LSTM
    weights as arrays, and the feature configuration and channel names.
    """
    from .singing import train_singing as _train

    bar = progress.callback("epochs", epochs)
    m = _train(list(takes), inputs=tuple(inputs), nmf_k=nmf_k, look_back_s=look_back_s, hidden=hidden,
               layers=layers, batch=batch, epochs=epochs, recipe=recipe, held_out=held_out, patience=patience,
               lr=lr, weight_decay=weight_decay, seed=seed, threads=threads, min_duration=min_duration,
               want_duration=want_duration, mouth_takes=list(mouth_takes or []),
               base=None if base == "lstm" else base, look_ahead_s=look_ahead_s, mode=mode,
               phrase_gap=phrase_gap, skip=skip, on_progress=bar)
    return Model(kind=m["kind"], config=m["config"], arrays=m["arrays"])


@node("face.save_model", version=1, output="file")
def save_model(model: Model, *, path: Annotated[str, OutputFile("model file (.npz, no pickle)")]) -> File:
    """Write a singing-face model to a .npz file (arrays plus its JSON configuration)."""
    from .modelio import save_model as _save

    with atomic_path(path) as tmp:
        _save({"kind": model.kind, "config": model.config, "arrays": model.arrays}, tmp)
    return File(path)


@node("face.load_model", version=1, output="model")
def load_model(*, path: Annotated[str, InputFile("model file written by face.save_model")]) -> Model:
    """Read a singing-face model file (weights only: nothing in it can run code)."""
    from .modelio import load_model as _load
    from .singing import model_parts

    m = _load(path)
    model_parts(m)  # raises on a model of another kind
    return Model(kind=m["kind"], config=m["config"], arrays=m["arrays"])


class SingingFeatures(NamedTuple):
    features: Track
    mouth: Track


@node("face.singing_features", version=1)
def singing_features(model: Model, audio: Audio, song: SongInfo) -> SingingFeatures:
    """The singing-face network's inputs for a whole song, and the mouth weights.

    `features` [T frames, D_in channels named by the model's ``input_names``]: the voice
    features, song information and mouth estimate the model was trained with, min-max
    normalised with its training ranges. `mouth` [T, M]: the mouth model's weights in [0, 1]
    (ARKit mouth and jaw names), which face.nmf_decode puts in front of the decoded face.
    Both at the model's frame rate.
    """
    from .singing import model_parts, singing_inputs

    config, _ = model_parts(model)
    x, mouth = singing_inputs(model, audio.samples, audio.sr, song)
    meta = {"audio": audio.name, "song": song.source, "model": config["train"]["takes"]}
    return SingingFeatures(features=Track(fps=config["fps"], channels=list(config["input_names"]), values=x, meta=meta),
                           mouth=Track(fps=config["fps"], channels=list(config["mouth_channels"]), values=mouth,
                                       meta=dict(meta)))


@node("face.lstm_predict", version=1, output="activations")
def lstm_predict(model: Model, features: Track, *,
                 threads: Annotated[int | Literal["auto"], Param("torch CPU threads; auto: half the CPUs, 1 to 4")] = "auto") -> Track:
    """The LSTM (seed section 4.3) over look-back windows of the features: the NMF activations.

    `activations` [T frames, K channels ``nmf:0 .. nmf:K-1``]: ``H`` of ``X ~= H W^T`` on the
    model's basis (>= 0). A model trained without NMF predicts the normalised face
    parameters directly: its channels are ``norm:<name>`` [T, D].
    """
    from .singing import activation_channels, check_channels, lstm_activations, model_parts

    config, _ = model_parts(model)
    check_channels("features", features.channels, config["input_names"])
    h = lstm_activations(model, features.values, threads=threads)
    return Track(fps=features.fps, channels=activation_channels(config), values=h, start=features.start,
                 meta=dict(features.meta))


@node("face.nmf_decode", version=1, output="animation")
def nmf_decode(model: Model, activations: Track, mouth: Track | None = None) -> Track:
    """Decode activations into the face: ``X = H W^T`` on the model's NMF basis, un-normalised,
    the mouth weights (optional) in front.

    `animation` [T frames, channels: mouth, non-mouth weights in [0, 1], head yaw/pitch/roll
    in degrees], at the activations' frame rate. The activations may come from any source
    on the model's basis, not only face.lstm_predict. For a model trained without NMF the
    activations are the normalised parameters (``norm:<name>``) and decoding only
    un-normalises them; activations whose channels are not the model's are an error.
    """
    from .singing import activation_channels, check_channels, decode_activations, model_parts

    config, _ = model_parts(model)
    check_channels("activations", activations.channels, activation_channels(config))
    if mouth is not None:
        check_channels("mouth", mouth.channels, config["mouth_channels"])
        if mouth.fps != activations.fps or mouth.n_frames != activations.n_frames:
            raise InputError(f"mouth: {mouth.n_frames} frames at {mouth.fps:g} fps for {activations.n_frames} frames "
                             f"of activations at {activations.fps:g} fps")
    channels, values = decode_activations(model, activations.values, None if mouth is None else mouth.values)
    return Track(fps=activations.fps, channels=channels, values=values, start=activations.start,
                 meta=dict(activations.meta))


@node("face.predict_singing", version=1, output="animation")
def predict_singing(model: Model, audio: Audio, song: SongInfo, *,
                    threads: Annotated[int | Literal["auto"], Param("torch CPU threads; auto: half the CPUs, 1 to 4")] = "auto") -> Track:
    """Face animation for a whole song: mouth weights from the mouth model, non-mouth weights and
    head yaw/pitch/roll (degrees) from the LSTM, at the model's frame rate.

    face.singing_features -> face.lstm_predict -> face.nmf_decode in one node (the stages a
    graph can show and swap one by one).
    """
    inputs = singing_features(model, audio, song)
    return nmf_decode(model, lstm_predict(model, inputs.features, threads=threads), inputs.mouth)


@node("face.demo_rig", version=1, output="rig")
def demo_rig() -> Rig:
    """A procedural head with ARKit's 52 blendshapes (a stand-in when no character rig is given)."""
    import numpy as np

    from .usdface import demo_face_rig

    r = demo_face_rig()
    tris = []
    s = 0
    for c in r["face_counts"]:
        f = r["face_indices"][s:s + c]
        tris += [[f[0], f[k], f[k + 1]] for k in range(1, c - 1)]
        s += c
    mesh = Mesh(points=r["points"], triangles=np.array(tris, dtype=np.int64), name="Face",
                face_counts=r["face_counts"].astype(np.int64), face_indices=r["face_indices"].astype(np.int64))
    return Rig(neutral=mesh, names=r["names"], offsets=r["offsets"], meta={"neck": r["neck"].tolist()})


class FaceStage(NamedTuple):
    stage: Stage
    report: Table


@node("face.write_animation", version=1)
def write_animation(animation: Track, rig: Rig, song: SongInfo | None = None, *,
                    path: Annotated[str, OutputFile("USD file to write (.usda or .usdc)")],
                    neck: Annotated[list[float] | None, Param("head joint pivot; empty: the rig's meta "
                                                              "'neck', else the bottom of its bounding box")] = None,
                    ) -> FaceStage:
    """Write a face animation onto a blendshape rig as a UsdSkel stage.

    blendShapeWeights of every channel the rig has (matched by ARKit name, any case) and the
    head joint's rotation from yaw/pitch/roll, one time sample per frame, timeCodesPerSecond
    = the animation's fps. With a `song`, its tempo and beats are stamped as KaguraMusicAPI.
    """
    import numpy as np

    from .usdface import write_face_usd

    pts = np.asarray(rig.neutral.points)
    if rig.neutral.face_counts is not None:
        counts, idx = rig.neutral.face_counts, rig.neutral.face_indices
    else:
        counts = np.full(len(rig.neutral.triangles), 3)
        idx = np.asarray(rig.neutral.triangles).ravel()
    if neck is not None and len(neck) != 3:
        raise InputError(f"{path}: neck needs 3 numbers (the head joint's x, y, z), got {list(neck)}")
    if neck is None:
        neck = rig.meta.get("neck") or [float(pts[:, 0].mean()), float(pts[:, 1].min()), float(pts[:, 2].mean())]
    music = None
    if song is not None:
        music = {"bpm": song.tempo_bpm, "beat_times": song.beats.tolist(),
                 "downbeat_times": song.downbeats.tolist(), "source": song.source}
    info = write_face_usd(path, channels=list(animation.channels), values=animation.values, fps=animation.fps,
                          points=pts, face_counts=counts, face_indices=idx, shape_names=list(rig.names),
                          shape_offsets=rig.offsets, neck=neck, mesh_name=rig.neutral.name or "Face",
                          provenance=_provenance(), music=music)
    rows = [["frames", info["frames"]], ["shapes animated", info["shapes_animated"]],
            ["head rotation", "yes" if info["head"] else "no"],
            ["channels without a shape on the rig", ", ".join(info["unmatched_channels"]) or "none"]]
    return FaceStage(stage=Stage(path), report=Table(title=f"face animation {path}", columns=["what", "value"], rows=rows))


class SingingEvaluation(NamedTuple):
    table: Table
    individuality: Table
    tempo: Table
    figure: File


@node("face.evaluate_singing", version=2)
def evaluate_singing(dataset: SingerDataset, *,
                     train_song: Annotated[str, Param("song every singer's model is trained on")] = "song_a",
                     test_song: Annotated[str, Param("song it is tested on")] = "song_b",
                     tempo_song: Annotated[str | None, Param("the test song at another tempo; empty skips "
                                                             "the tempo test")] = "song_b_fast",
                     epochs: Annotated[int, Param("training epochs of every model (seed: 200)", ge=1)] = 200,
                     threads: Annotated[int | Literal["auto"], Param("torch CPU threads; auto: half the CPUs, 1 to 4")] = "auto",
                     seeds: Annotated[list[int], Param("training seeds; the tables average over them")] = [0],  # noqa: B006
                     mouth_from_all: Annotated[bool, Param("fit the mouth model on every singer's training "
                                                           "song (never on the test song)")] = True,
                     figure: Annotated[str, OutputFile("PNG of predicted vs captured curves")] = "singing_curves.png",
                     ) -> SingingEvaluation:
    """The seed's Table 4.1 on a data set (each input group ablated, NMF vs none, a mean-pose
    floor), the individuality check, and tempo robustness with time-stretch augmentation.

    MSE over the non-mouth weights (in %) and head angles (in degrees); see
    kagura.nodes.face.evaluate for the protocol.
    """
    from .evaluate import ABLATIONS, STATEFUL_ROW, evaluate_singers, overall, plot_curves

    if not seeds:
        raise InputError("seeds: give at least one training seed (the tables average over them)")
    n_singers = len({t.singer for t in dataset.takes})
    n_models = n_singers * ((len(ABLATIONS) + 1) * len(seeds) + (1 if tempo_song else 0))
    res = evaluate_singers(dataset, train_song=train_song, test_song=test_song, tempo_song=tempo_song,
                           epochs=epochs, threads=threads, seeds=seeds, mouth_from_all=mouth_from_all,
                           on_progress=progress.callback("models", n_models))
    singers = res["singers"]
    cols = ["model"] + singers + ["all", "all: seed min-max", "weights (%^2)", "head (deg^2)"]
    rows = []
    for label in [a[0] for a in ABLATIONS] + [STATEFUL_ROW, "ridge baseline", "mean pose", "NMF reconstruction (floor)"]:
        per = res["table"][label]
        fr = sum(v["frames"] for v in per.values())
        spread = "-"
        if "all_seeds" in next(iter(per.values())):
            by_seed = [sum(v["all_seeds"][i] * v["frames"] for v in per.values()) / fr for i in range(len(seeds))]
            spread = f"{min(by_seed):.1f}-{max(by_seed):.1f}"
        rows.append([label] + [round(per[s]["all"], 3) for s in singers] + [round(overall(per), 3), spread,
                     round(sum(v["weights"] * v["frames"] for v in per.values()) / fr, 3),
                     round(sum(v["head"] * v["frames"] for v in per.values()) / fr, 3)])
    table = Table(title=f"Table 4.1 (kagura demo set): MSE of non-mouth weights (%) and head angles (deg), "
                        f"trained on {train_song}, tested on {test_song}, {epochs} epochs (the seed's windowed "
                        f"network; one row kagura's stateful one), "
                        f"mean over seeds {list(seeds)}",
                  columns=cols, rows=rows,
                  notes="seed (its own data): NMF 81.93, no NMF 102.54, Sing+Song 88.88, Sing 90.77")
    ind_rows = [[s, round(v["same_singer_other_song"], 3),
                 "-" if v["other_singer_same_song"] is None else round(v["other_singer_same_song"], 3)]
                for s, v in res["individuality"].items()]
    individuality = Table(title="Individuality: a singer's full model tested on ...",
                          columns=["singer", f"same singer, {test_song}", f"other singers, {train_song}"],
                          rows=ind_rows)
    tempo_rows = [[s] + [round(x, 3) for x in v.values()] for s, v in res["tempo"].items()]
    tempo_cols = ["singer"] + (list(next(iter(res["tempo"].values())).keys()) if res["tempo"] else [])
    tempo = Table(title="Tempo robustness: plain vs time-stretch-augmented training", columns=tempo_cols,
                  rows=tempo_rows, notes="" if tempo_rows else "skipped (no tempo_song)")
    with atomic_path(figure) as tmp:
        plot_curves(res["curves"], tmp)
    return SingingEvaluation(table=table, individuality=individuality, tempo=tempo, figure=File(figure))


# --------------------------------------------------------------------------- live nodes
@node("face.live_predict", version=1, output="frame")
class LivePredict:
    """The singing face, live: each tick pushes the audio block and outputs the newest face frame.

    The frame is a dict (kagura.nodes.face.live): index, t, song_t, weights {ARKit name: value},
    head {yaw, pitch, roll} in degrees and head_wxyz (the same rotation as a quaternion),
    latency_s (audio-to-face: >= 0.021 s for a causal model, look_ahead_s=0, which the live graphs
    use; >= 0.155 s at 30 fps for the seed's look-ahead model), and `frames`, every frame this block
    produced (0, 1 or more), for a recorder. Frames equal face.predict_singing's on the same
    audio. Until the first frame is out it is the neutral face with index None.
    """

    def __init__(self, *, threads: Annotated[int, Param("torch CPU threads of the per-block network pass", ge=1)] = 1):
        from .live import warm_up

        warm_up(threads=threads)  # imports and first calls (1.5 s) before the loop, not in its first tick
        self.threads = threads
        self.predictor = None
        self.t = 0.0

    def tick(self, t: float, events: list, model: Model, block: dict, song: SongInfo) -> dict:
        if self.predictor is None:
            from .live import LiveFacePredictor

            self.predictor = LiveFacePredictor(model, song, threads=self.threads)
        self.t = t
        return self.predictor.push(block, t)

    def close(self):
        # the look-ahead's last frames: the recorder's close() receives them as this final frame
        return None if self.predictor is None else self.predictor.finish(self.t)


@node("face.record_live", version=1)
class RecordLive:
    """Record the live face frames; when the loop ends, write them as the singing-face UsdSkel stage.

    The stage is written by face.write_animation's code (the same writer as the batch singing
    graph), one time sample per face frame at the model's fps, the song's beats stamped.
    """

    def __init__(self, *, path: Annotated[str, OutputFile("USD file to write (.usda or .usdc)")],
                 neck: Annotated[list[float] | None, Param("head joint pivot; empty: the rig's meta 'neck'")] = None):
        from .live import FaceRecording

        self.path, self.neck = path, neck
        self.recording = FaceRecording()
        self.rig = self.song = None

    def tick(self, t: float, events: list, frame: dict, rig: Rig, song: SongInfo | None = None) -> FaceStage:
        self.rig, self.song = rig, song
        self.recording.add(frame)
        return FaceStage(stage=None, report=None)

    def close(self, frame: dict | None = None):
        if self.rig is None:
            return None  # never ticked: nothing to write
        rec = self.recording
        rec.add(frame)  # the predictor's flushed frames (those already seen are skipped)
        values = rec.values()
        track = Track(fps=rec.fps, channels=rec.channels, values=values, meta={"live": True})
        out = write_animation(track, self.rig, self.song, path=self.path, neck=self.neck)
        lat = sorted(rec.latencies)
        rows = list(out.report.rows)
        if lat:
            rows.append(["audio-to-face latency (s): min, median, max",
                         f"{lat[0]:.4f}, {lat[len(lat) // 2]:.4f}, {lat[-1]:.4f}"])
        return FaceStage(stage=out.stage, report=Table(title=f"live {out.report.title}", columns=out.report.columns,
                                                       rows=rows))
