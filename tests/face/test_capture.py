"""Capture import: Live Link Face CSV (real and written), plain CSV, USD read-back; bad files."""
import csv
from pathlib import Path

import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.face.arkit import ARKIT_52, EYE_CHANNELS, HEAD_CHANNELS, split_mouth
from kagura.nodes.face.capture import read_capture, read_livelink_csv, read_weights_csv, write_livelink_csv

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
SAD = SHARED / "data" / "face_capture" / "livelinkface_sad_60fps.csv"


def test_real_live_link_face_file():
    if not SAD.is_file():
        pytest.skip("needs ../shared/data/face_capture/livelinkface_sad_60fps.csv")
    fps, channels, values, meta = read_livelink_csv(SAD)
    assert fps == 60.0 and values.shape == (1825, 61) and meta["dropped"] == []
    assert channels[:52] == ARKIT_52 and channels[52:55] == HEAD_CHANNELS
    # every channel where its header says, although the file orders them differently from ARKit
    # (JawRight before JawLeft, MouthRight before MouthLeft ...)
    rows = list(csv.reader(open(SAD)))
    header = rows[0]
    assert header.index("JawRight") < header.index("JawLeft")
    for name in ARKIT_52:
        col = header.index(name[0].upper() + name[1:])
        np.testing.assert_allclose(values[:, channels.index(name)], [float(r[col]) for r in rows[1:]], atol=1e-6)
    np.testing.assert_allclose(values[:, channels.index("leftEyeYaw")],
                               np.degrees([float(r[header.index("LeftEyeYaw")]) for r in rows[1:]]), atol=1e-4)
    # the phone's clock runs slightly slow against the timecode: FF skips three times, no frame is lost
    assert 59.8 < meta["timecode_fps"] < 60.0


def _write(tmp_path, values, *, fps=30, shuffle=False, count_spelling="BlendshapeCount", start=0, drop=()):
    cols = ARKIT_52 + HEAD_CHANNELS + EYE_CHANNELS
    names = [c[0].upper() + c[1:] for c in cols]
    order = np.random.default_rng(0).permutation(len(cols)) if shuffle else np.arange(len(cols))
    path = tmp_path / "take.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["Timecode", count_spelling] + [names[i] for i in order])
        for i, row in enumerate(values):
            if i in drop:
                continue
            fr = start + i
            w.writerow([f"10:00:{fr // fps:02d}:{fr % fps:02d}.000", 61] + [f"{row[j]:.6f}" for j in order])
    return path


def test_column_order_and_header_spelling_do_not_matter(tmp_path):
    vals = np.random.default_rng(1).random((40, 61))
    a = read_livelink_csv(_write(tmp_path, vals), head_units="degrees")
    b = read_livelink_csv(_write(tmp_path, vals, shuffle=True, count_spelling="BlendShapeCount"), head_units="degrees")
    assert a[0] == b[0] == 30.0
    np.testing.assert_allclose(a[2], vals, atol=1e-6)
    np.testing.assert_allclose(b[2], vals, atol=1e-6)


def test_dropped_frames_are_filled_and_reported(tmp_path):
    vals = np.tile(np.arange(40, dtype=float)[:, None] / 40, (1, 61))
    path = _write(tmp_path, vals, drop=(10, 11, 25))
    fps, ch, v, meta = read_livelink_csv(path, head_units="degrees")
    assert v.shape[0] == 40
    np.testing.assert_allclose(v[:, 0], vals[:, 0], atol=1e-6)   # a linear ramp is filled exactly
    assert meta["dropped"] == [{"after_line": 11, "frames": 2}, {"after_line": 24, "frames": 1}]
    with pytest.raises(InputError, match=r"3 dropped frame\(s\) at 30 fps: 2 after line 11, 1 after line 24"):
        read_livelink_csv(path, on_gap="error")


def test_missing_columns_are_all_named(tmp_path):
    path = _write(tmp_path, np.zeros((5, 61)))
    rows = list(csv.reader(open(path)))
    drop = {rows[0].index("JawOpen"), rows[0].index("HeadRoll")}
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows([[c for i, c in enumerate(r) if i not in drop] for r in rows])
    with pytest.raises(InputError, match=r"take.csv: line 1: the header lacks 2 Live Link Face column\(s\): jawOpen, headRoll"):
        read_livelink_csv(path)


def test_nan_and_text_cells_name_line_and_column(tmp_path):
    path = _write(tmp_path, np.zeros((5, 61)))
    rows = list(csv.reader(open(path)))
    rows[3][rows[0].index("BrowInnerUp")] = "nan"
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    with pytest.raises(InputError, match=r"take.csv: line 4, column 'browInnerUp' is nan"):
        read_livelink_csv(path)
    rows[3][rows[0].index("BrowInnerUp")] = ""
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    with pytest.raises(InputError, match=r"line 4, column 'browInnerUp': '' is not a number"):
        read_livelink_csv(path)


def test_timecodes_that_go_back_are_an_error(tmp_path):
    path = _write(tmp_path, np.zeros((6, 61)))
    rows = list(csv.reader(open(path)))
    rows[4][0], rows[5][0] = rows[5][0], rows[4][0]
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    with pytest.raises(InputError, match=r"line 6: timecode 10:00:00:03.000 is not after line 5's 10:00:00:04.000"):
        read_livelink_csv(path)
    rows[4][0] = "yesterday"
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    with pytest.raises(InputError, match=r"line 5: timecode 'yesterday' is not HH:MM:SS:FF.mmm"):
        read_livelink_csv(path)


def test_writer_and_reader_agree(tmp_path):
    vals = np.random.default_rng(2).random((90, 55)).astype(np.float32)  # > 1 s, so the rate can be inferred
    vals[:, 52:] = (vals[:, 52:] - 0.5) * 40  # degrees
    write_livelink_csv(tmp_path / "w.csv", ARKIT_52 + HEAD_CHANNELS, vals, 60.0, start="01:02:03:04")
    fps, ch, v, meta = read_capture(tmp_path / "w.csv")
    assert fps == 60.0 and meta["format"] == "livelinkface" and meta["timecode_start"] == "01:02:03:04.000"
    np.testing.assert_allclose(v[:, :55], vals, atol=1e-5)


def test_plain_csv_of_named_weights(tmp_path):
    path = tmp_path / "weights.csv"
    t = np.arange(0, 2, 1 / 24)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "JawOpen", "myShape"])
        w.writerows([[f"{x:.6f}", f"{x / 2:.6f}", "0.25"] for x in t])
    fps, ch, v, meta = read_capture(path)
    assert fps == 24.0 and ch == ["jawOpen", "myShape"] and v.shape == (48, 2)
    np.testing.assert_allclose(v[:, 0], t / 2, atol=1e-5)
    with pytest.raises(InputError, match="no time column 'seconds'"):
        read_weights_csv(path, time_column="seconds")
    lines = path.read_text().splitlines()
    lines[5], lines[6] = lines[6], lines[5]
    path.write_text("\n".join(lines))
    with pytest.raises(InputError, match=r"line 7: time .* is not after line 6's"):
        read_weights_csv(path)


def test_mouth_split_is_configurable():
    mouth, rest = split_mouth(ARKIT_52)
    assert "jawOpen" in mouth and "tongueOut" in mouth and "cheekPuff" in rest and "browInnerUp" in rest
    assert len(rest) == 24
    mouth2, rest2 = split_mouth(ARKIT_52, ("jaw", "mouth", "tongue", "cheekPuff"))
    assert "cheekPuff" in mouth2 and len(rest2) == 23
