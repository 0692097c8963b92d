"""The evaluation protocol on a tiny data set: every row, seeds averaged, the floors computed right."""
import numpy as np

from kagura.nodes.face.evaluate import (ABLATIONS, STATEFUL_ROW, evaluate_singers, face_mse, mean_pose_mse,
                                        plot_curves)
from kagura.nodes.face.synthetic import demo_takes
from kagura.nodes.face.types import SingerDataset


def _short(tk, seconds=21.0):
    tk.audio = tk.audio[:int(seconds * tk.sr)]
    tk.capture = tk.capture[:int(seconds * tk.fps)]
    return tk


def test_protocol_on_two_singers(tmp_path):
    takes = [_short(t) for t in demo_takes(singers=["aiko", "bao"], tempo_test=False)]
    ds = SingerDataset(takes=takes)
    res = evaluate_singers(ds, train_song="song_a", test_song="song_b", epochs=1, threads=1, seeds=[0, 1],
                           lstm={"hidden": 8, "layers": 1})
    # the seed's windowed rows, and the full model with kagura's stateful network beside them
    assert set(res["table"]) == {a[0] for a in ABLATIONS} | {STATEFUL_ROW, "ridge baseline", "mean pose",
                                                             "NMF reconstruction (floor)"}
    assert res["models"]["aiko"]["config"]["lstm"]["mode"] == "windowed"
    for label, per in res["table"].items():
        assert set(per) == {"aiko", "bao"}
        for v in per.values():
            assert np.isfinite(v["all"]) and v["all"] > 0
            if label not in ("ridge baseline", "mean pose", "NMF reconstruction (floor)"):
                assert len(v["all_seeds"]) == 2 and np.isclose(v["all"], np.mean(v["all_seeds"]))
    # the mean-pose row is exactly the training mean scored on the test take
    aiko_a, aiko_b = ds.get("aiko", "song_a"), ds.get("aiko", "song_b")
    targets = res["models"]["aiko"]["config"]["targets"]
    assert res["table"]["mean pose"]["aiko"]["all"] == mean_pose_mse(aiko_a, aiko_b, targets)["all"]
    assert set(res["individuality"]["bao"]) == {"same_singer_other_song", "other_singer_same_song"}
    plot_curves(res["curves"], tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 10_000


def test_face_mse_units():
    from kagura.nodes.face.singing import SingingTake

    chans = ["browInnerUp", "headYaw"]
    cap = np.zeros((10, 2), np.float32)
    tk = SingingTake(name="t", audio=np.zeros(10), sr=10, fps=1.0, channels=chans, capture=cap, song=None)
    pred = np.tile([[0.1, 2.0]], (10, 1))
    e = face_mse(chans, pred, tk, chans)
    # 0.1 of a weight is 10 %: 100; 2 degrees: 4
    assert np.isclose(e["weights"], 100.0) and np.isclose(e["head"], 4.0) and np.isclose(e["all"], 52.0)


def test_nmf_floor_is_below_every_nmf_model():
    """The floor row is what it says: no trained NMF model scores below it."""
    takes = [_short(t) for t in demo_takes(singers=["chiara"], tempo_test=False)]
    ds = SingerDataset(takes=takes)
    res = evaluate_singers(ds, train_song="song_a", test_song="song_b", epochs=2, threads=1,
                           lstm={"hidden": 8, "layers": 1})
    floor = res["table"]["NMF reconstruction (floor)"]["chiara"]["all"]
    assert 0 < floor < res["table"]["mean pose"]["chiara"]["all"]
    for label, _, k in ABLATIONS:
        if k:
            assert res["table"][label]["chiara"]["all"] > floor
