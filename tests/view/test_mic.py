"""The singer's microphone at the performer's page, in a real headless Chromium whose fake
microphone plays a WAV: the audio goes up the page's WebSocket into the live singing
predictor, the face comes back to the performer and audience pages, and the microphone
stopping leaves the show running with the neutral face.

The voice is vocadito_1 (a real solo singer, ../shared/data) when it is there, else a demo
take of the seeded generator. Run as a script to print the measurements:

    .venv/bin/python tests/view/test_mic.py
"""
from __future__ import annotations

import json
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
if __name__ == "__main__":
    sys.path.insert(0, str(REPO))

from kagura.nodes.view.mic import MicInput, encode_block  # noqa: E402

from tests.view.conftest import CHROMIUM, launch  # noqa: E402,F401
VOCADITO = REPO.parent / "shared" / "data" / "audio" / "vocadito_1.wav"
VOICE_S = 8.0
SR = 24000
#: the windows (s) of the take placed on the WAV one by one (Chromium may skip audio under load)
WINDOW_S = 0.05
#: the streaming/offline equivalence of tests/face/test_live.py (the same predictor, the same samples)
ATOL = 2e-4
#: face channels of the live show against the offline prediction of the WAV laid where the take
#: heard it (window by window), gain-matched: Pearson correlation per channel that moves, on the
#: frames half a second inside runs of heard audio; the median over channels must pass MIN_CORR,
#: every channel MIN_CORR_ANY. Not 1, and not the ATOL above: Chromium's fake device plays the
#: file at its own level and through its own resampler (48 kHz file -> 24 kHz context: the
#: audio windows match the file at waveform correlation 0.997-1.0, not exactly), and where it
#: skipped audio the windows' seams are not the browser's. Measured on four takes of vocadito_1
#: (machine at load 9-16 on 2 cores): median 0.992-0.994, min 0.957-0.985. Without ../shared the
#: page sings the demo take, whose synthetic phrases repeat themselves: the window-by-window
#: placement of the fake device's loop is ambiguous in places and channels then drop (measured:
#: median 0.975, min 0.752 alone; median 0.91 inside the full suite), so there the comparison with
#: the WAV is printed, not asserted: the recording still equals the offline prediction of what the
#: loop received (ATOL) and the face still has to move. The bounds are the real voice's (CI has
#: ../shared).
MIN_CORR, MIN_CORR_ANY = 0.95, 0.9


def fake_mic_args(wav: Path) -> list[str]:
    return ["--no-sandbox", "--use-angle=swiftshader", "--disable-gpu", "--use-fake-device-for-media-stream",
            "--use-fake-ui-for-media-stream", f"--use-file-for-fake-audio-capture={wav}"]


# --------------------------------------------------------------------------- the uplink alone
def test_mic_input_blocks_bounds_and_silence():
    mic = MicInput(SR, max_buffer_s=0.5, stall_s=0.25)
    # nothing on: silence up to the loop's time, no gap on the sample clock
    b0 = mic.take(0.1)
    assert len(b0["samples"]) == 2400 and not b0["samples"].any() and b0["source"] == "microphone"
    assert mic.receive(1, '{"mic": "on", "sr": 24000}') and not mic.receive(2, encode_block(0, 0.0, np.ones(10)))
    y = np.sin(np.arange(2400) / 10.0) * 0.5
    assert mic.receive(1, encode_block(0, 1000.0, y))
    b1 = mic.take(0.2)
    assert b1["t0"] == pytest.approx(0.1) and b1["index"] == 1
    np.testing.assert_allclose(b1["samples"], y, atol=1 / 32767)   # int16 on the wire
    # the page time of a sample: the block's last sample was at 1000 ms
    assert mic.page_ms(0.1 + 2399 / SR) == pytest.approx(1000.0) and mic.page_ms(0.1) == pytest.approx(1000 - 2399 / 24)
    assert mic.page_ms(0.05) is None                               # silence has no page time
    # a page sending faster than twice real time loses the excess (counted)
    for i in range(200):
        mic.receive(1, encode_block(i + 1, 1000.0 + i, np.zeros(2400)))
    st = mic.stats()
    assert st["dropped_rate"] > 100 and st["on"] and st["blocks"] < 10
    assert len(mic.take(0.3)["samples"]) == 2400 * (st["blocks"] - 1)
    # at most buffer_s waits for the loop (a loop that stalls): the oldest samples go
    fast = MicInput(SR, max_buffer_s=0.5, max_rate=1000.0)
    fast.receive(1, '{"mic": "on", "sr": 24000}')
    for i in range(20):
        fast.receive(1, encode_block(i, 1000.0 + i, np.full(2400, i / 40)))
    got = fast.take(0.0)["samples"]
    assert len(got) == 5 * 2400 and got[0] == pytest.approx(15 / 40, abs=1e-4)
    assert fast.stats()["dropped_buffer"] == 15 * 2400
    # junk is counted, not fatal; another page's "off" does not stop this one
    for junk in ("{", '{"mic": "on", "sr": 5}', "[]", b"\x00"):
        mic.receive(1, junk)
    mic.receive(2, '{"mic": "off"}')
    assert mic.stats()["bad"] == 4 and mic.stats()["on"]
    # the page closing turns it off: silence again up to the loop's time
    mic.detach(1)
    b = mic.take(5.0)
    assert not mic.on and b["t0"] + len(b["samples"]) / SR == pytest.approx(5.0)


def test_an_attached_consumer_gets_every_sample_once_as_it_arrives():
    """At once: after attach, each page message reaches the consumer on the receiving thread
    (here: this one) before any take; silence filled in too; the loop's blocks carry the same
    samples with the index the consumer had, and without attach nothing changes."""
    mic = MicInput(SR, stall_s=0.25)
    fed = []
    b0 = mic.take(0.01)                                 # 240 samples of silence, no consumer yet
    assert b0["index"] == 0 and b0["attach"] == mic.attach and len(b0["samples"]) == 240
    mic.receive(1, '{"mic": "on", "sr": 24000}')
    rng = np.random.default_rng(0)
    y = [rng.uniform(-0.5, 0.5, 128) for _ in range(30)]
    mic.receive(1, encode_block(0, 1000.0, y[0]))       # before the attach: waits for the consumer
    assert fed == []
    mic.attach(fed.append)
    assert len(fed) == 1 and fed[0]["t0"] == pytest.approx(240 / SR) and fed[0]["index"] == 1
    for k in range(1, 30):
        mic.receive(1, encode_block(k, 1000.0 + k * 128 / 24, y[k]))
        assert len(fed) == k + 1 and fed[-1]["arrived"] is not None    # at once, not at the take
    b1 = mic.take(0.2)
    assert b1["index"] == fed[-1]["index"] == 30       # the consumer's last block: it skips this one
    np.testing.assert_array_equal(b1["samples"], np.concatenate([f["samples"] for f in fed]))
    np.testing.assert_allclose(b1["samples"], np.concatenate(y), atol=1 / 32767)
    assert [f["t0"] for f in fed] == pytest.approx([(240 + 128 * k) / SR for k in range(30)])
    assert mic.page_ms(fed[5]["t0"] + 127 / SR) == pytest.approx(1000.0 + 5 * 128 / 24)
    # a second consumer that had b1 attaches after one more message: it gets that one (an index
    # past b1's), and both get the next; the first is not fed twice
    mic.receive(1, encode_block(30, 2000.0, y[0]))
    fed2 = []
    mic.attach(fed2.append)
    mic.receive(1, encode_block(31, 2000.0 + 128 / 24, y[1]))
    assert [f["index"] for f in fed2] == [31, 32] and [f["index"] for f in fed[-2:]] == [31, 32]
    assert fed2[0]["t0"] == fed[-2]["t0"] and len(fed) == 32
    np.testing.assert_array_equal(mic.take(0.3)["samples"], np.concatenate([f["samples"] for f in fed2]))
    # the microphone stops: the silence take fills in reaches the consumer, in clock order
    mic.receive(1, '{"mic": "off"}')
    b2 = mic.take(0.5)
    assert fed[-1]["index"] == fed2[-1]["index"] == b2["index"] == 33 and not fed[-1]["samples"].any()
    assert fed[-1]["t0"] == pytest.approx((240 + 32 * 128) / SR) and fed[-1]["arrived"] == 0.5
    assert b2["t0"] + len(b2["samples"]) / SR == pytest.approx(0.5)
    # detached, or a microphone made with at_once=False: the loop's blocks alone, one index each
    mic.attach(None)
    assert mic.take(0.6)["index"] == 34 and len(fed) == 33
    assert "attach" not in MicInput(SR, at_once=False).take(0.1)


def test_mic_input_resamples_a_page_at_its_own_rate():
    mic = MicInput(SR)
    mic.receive("p", '{"mic": "on", "sr": 48000}')
    t = np.arange(48000) / 48000
    y = 0.5 * np.sin(2 * np.pi * 440 * t)
    for k in range(0, 48000, 480):
        mic.receive("p", encode_block(k, k / 48, y[k:k + 480]))
        mic._tokens = 1e9   # the test sends a second of audio at once
    got = mic.take(0.0)["samples"]
    # soxr holds back its filter's delay (about 30 ms at HQ) until more audio comes
    assert 24000 - 0.04 * SR < len(got) <= 24000
    ref = 0.5 * np.sin(2 * np.pi * 440 * np.arange(len(got)) / SR)
    # soxr's delay is compensated; the middle matches the 24 kHz sine
    mid = slice(2000, len(got) - 2000)
    assert np.abs(got[mid] - ref[mid]).max() < 2e-3


def test_without_a_page_the_show_runs_on_silence(model, aiko_takes, tmp_path, cache_dir):
    """No browser at all (`kagura live --fast`): the microphone node fills silence on the
    loop's clock, the face is predicted from it, recorded, and the stage validates."""
    import soundfile as sf

    from kagura.runner.cache import Cache
    from kagura.runner.live import run_live
    from kagura.runner.spec import load_graph
    from tests.live.probe import free_port

    from . import livenodes  # noqa: F401  (registers test_view.demo_frames)

    song = aiko_takes["song_b"].song
    graph = load_graph(mic_graph(tmp_path, free_port(), model, song), {}, out_dir=tmp_path / "out")
    r = run_live(graph, Cache(cache_dir), frames=120, realtime=False)
    assert r.ok, r.error
    take, sr = sf.read(tmp_path / "out" / "take.wav", dtype="float32")
    assert sr == SR and len(take) == round(119 / 60 * SR) and not take.any()
    assert r.after["check"].status == "ran" and r.final["view"]["clients"] == 0


# --------------------------------------------------------------------------- the page in Chromium
@pytest.fixture(scope="module")
def voice(tmp_path_factory, aiko_takes):
    """(wav for the fake device, 48 kHz int16; the voice at 24 kHz; song info; name)."""
    import soundfile as sf

    from kagura.nodes.audio.io import load_audio

    d = tmp_path_factory.mktemp("mic")
    if VOCADITO.is_file():
        from kagura.nodes.audio.song import song_from_audio

        y, _ = load_audio(VOCADITO, SR)
        y = y[:int(VOICE_S * SR)]
        song, name = song_from_audio(y, SR, name="vocadito_1"), "vocadito_1 (real voice)"
    else:
        tk = aiko_takes["song_b"]
        y, _ = load_audio_array(tk.audio, tk.sr)
        y = y[:int(VOICE_S * SR)]
        song, name = tk.song, "demo take aiko song_b"
    y48, _ = load_audio_array(y, SR, 48000)
    sf.write(d / "voice48k.wav", y48, 48000, subtype="PCM_16")
    return d / "voice48k.wav", y, song, name


def load_audio_array(y, sr, to=SR):
    import soxr

    return soxr.resample(np.asarray(y, dtype=np.float32), sr, to).astype(np.float32), to


@pytest.fixture(scope="module")
def model(aiko_takes):
    from kagura.nodes.face.singing import train_singing

    return train_singing([aiko_takes["song_a"]], epochs=2, hidden=16, layers=2, threads=1)


@pytest.fixture(scope="module")
def browser_factory(playwright):
    return lambda args: launch(playwright, args)


def mic_graph(tmp: Path, port: int, model, song, *, at_once: bool = True) -> Path:
    """The live graph: demo dance frames and the face on the page, the page's microphone into
    the live singing predictor, the face recorded to a validated stage, the take to a WAV.
    `at_once`: the microphone node's (False: the predictor waits for the loop's frames)."""
    from kagura.nodes.audio.song import write_midi
    from kagura.nodes.face.modelio import save_model

    save_model(model, tmp / "model.npz")
    write_midi(song, tmp / "score.mid")
    p = tmp / "mic.yaml"
    p.write_text(textwrap.dedent(f"""
        kagura: 1
        nodes:
          model:  {{type: face.load_model, params: {{path: "{tmp / 'model.npz'}"}}}}
          score:  {{type: audio.read_midi, params: {{path: "{tmp / 'score.mid'}"}}}}
          rig:    {{type: face.demo_rig}}
          mix:    {{type: test_view.demo_frames}}
          mic:    {{type: view.microphone, params: {{port: {port}, record: take.wav, at_once: {str(at_once).lower()}}}}}
          face:   {{type: face.live_predict, inputs: {{model: model.model, block: mic.block, song: score.song}}}}
          view:   {{type: view.dance, inputs: {{frame: mix.frame, face: face.frame, rig: rig.rig}}, params: {{port: {port}}}}}
          record: {{type: face.record_live, inputs: {{frame: face.frame, rig: rig.rig, song: score.song}},
                   params: {{path: face.usda}}}}
          check:  {{type: usd.validate, inputs: {{stage: record.stage}}}}
    """).lstrip())
    return p


def wait_listening(port: int, timeout: float) -> None:
    import socket

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.05)
    raise AssertionError(f"the show's server did not listen on {port} within {timeout} s")


def start_show(tmp: Path, port: int, model, song, cache_dir, *, at_once: bool = True, fps: float = 60.0):
    """Start :func:`mic_graph`'s show in real time on a thread, until ``livenodes.STOP`` is set.
    Returns (the thread, a dict that gets the live result as "r")."""
    from kagura.runner.cache import Cache
    from kagura.runner.live import run_live
    from kagura.runner.spec import load_graph

    from . import livenodes  # registers test_view.demo_frames and test_view.until_stopped

    graph_file = mic_graph(tmp, port, model, song, at_once=at_once)
    graph_file.write_text(graph_file.read_text() + "  until:  {type: test_view.until_stopped}\n")
    graph = load_graph(graph_file, {}, out_dir=tmp / "out")
    livenodes.STOP.clear()
    box = {}
    show = threading.Thread(target=lambda: box.update(r=run_live(graph, Cache(cache_dir), fps=fps, realtime=True)))
    show.start()
    return show, box


def python_page(port: int, y: np.ndarray, seconds: float, block: int = 128) -> dict:
    """Send `y` (looped) in real time as the page does, once the show's loop runs (its first
    frame came); collect each face frame's latency.

    Returns {"lat": ms per face frame, "faces": (index, cap ms, arrival ms) per face frame,
    "blocks": blocks sent}; the page's clock is ``time.perf_counter()`` in ms."""
    from websockets.sync.client import connect

    lat, faces, seen, done, running = [], [], set(), threading.Event(), threading.Event()
    with connect(f"ws://127.0.0.1:{port}/ws", open_timeout=30) as ws:
        def receive():
            while not done.is_set():
                try:
                    m = json.loads(ws.recv(timeout=0.5))
                except TimeoutError:
                    continue
                except Exception:  # noqa: BLE001 - the show ended
                    return
                if "frame" in m:
                    running.set()
                f = m.get("face")
                now = time.perf_counter() * 1000
                if f and f.get("cap") is not None and f["i"] not in seen:
                    seen.add(f["i"])
                    lat.append(now - f["cap"])
                    faces.append((f["i"], f["cap"], now))

        rx = threading.Thread(target=receive)
        rx.start()
        if not running.wait(120):
            done.set()
            raise AssertionError("the show sent no frame within 120 s")
        ws.send(json.dumps({"mic": "on", "sr": SR}))
        start, k = time.perf_counter(), 0
        while time.perf_counter() - start < seconds:
            # the block's last sample is "captured" at start + (k + 1) * block / SR
            due = start + (k + 1) * block / SR
            time.sleep(max(0.0, due - time.perf_counter()))
            i0 = (k * block) % (len(y) - block)
            ws.send(encode_block(k, due * 1000, y[i0:i0 + block]))
            k += 1
        ws.send(json.dumps({"mic": "off"}))
        time.sleep(0.5)
        done.set()
        rx.join()
    return {"lat": np.array(lat), "faces": faces, "blocks": k}


def run_show(browser_factory, voice, model, tmp_path, cache_dir, *, sing_s: float, after_s: float, png=None,
             audience: bool = True):
    """A real-time show with the performer's page on the fake microphone and an audience page:
    the microphone runs `sing_s` seconds once the face moves, then stops; the show goes on
    `after_s` seconds more and the test ends it (a loaded machine may take long to get there).
    `png`: a screenshot of the performer page while the microphone is on. `audience=False`
    opens the performer's page alone (the audience's screen is another machine at a show).

    Returns (live result, out dir, performer page measurements, audience page measurements or
    None)."""
    from tests.live.probe import free_port

    from . import livenodes

    wav, y, song, name = voice
    port = free_port()
    b = browser_factory(fake_mic_args(wav))
    show, box = start_show(tmp_path, port, model, song, cache_dir)
    try:
        wait_listening(port, 120)
        url = f"http://127.0.0.1:{port}/?stage=2d"
        perf, *aud = (b.new_page(viewport={"width": 1280, "height": 720}) for _ in range(1 + audience))
        errors = []
        aud = aud[0] if aud else None
        for pg, u in ((perf, url), (aud, url + "&audience=1"))[:1 + audience]:
            pg.on("pageerror", lambda e: errors.append(str(e)))
            pg.goto(u, timeout=60000)
        perf.wait_for_function("window.kaguraMic && window.kaguraMic.wanted", timeout=60000)
        perf.click("#mic")   # a real user gesture: the AudioContext may start
        perf.wait_for_function("window.kaguraMic.stats.state === 'on'", timeout=60000)
        perf.wait_for_function("window.kaguraFace.stats.faces > 30", timeout=60000)
        cv = ("(() => { const c = document.getElementById('cv-face'); return c.getContext('2d')"
              ".getImageData(0, 0, c.width, c.height).data.reduce((h, v, i) => (h * 31 + v * i) | 0, 0); })()")
        shots = []
        for _ in range(3):
            shots.append(perf.evaluate(cv))
            time.sleep(0.4)
        time.sleep(max(0.0, sing_s - 1.2))
        if png:
            perf.screenshot(path=str(png))
        mic_on = perf.evaluate("window.kaguraMic.stats")
        perf.evaluate("window.kaguraMic.stop('test: the track ended')")
        if aud is not None:
            aud.wait_for_function("window.kaguraFace.stats.mic === false && window.kaguraFace.stats.neutral",
                                  timeout=30000)
            at_stop = aud.evaluate("window.kaguraView.stats.received")
        time.sleep(after_s)
        page = perf.evaluate("({lat: window.kaguraFace.stats.lat, history: window.kaguraFace.stats.history,"
                             " drawn: window.kaguraFace.stats.drawn})")
        audience = None
        if aud is not None:
            audience = aud.evaluate("({drawn: window.kaguraFace.stats.drawn, mic: window.kaguraFace.stats.mic,"
                                    " neutral: window.kaguraFace.stats.neutral, received: window.kaguraView.stats.received,"
                                    " box: document.getElementById('facebox').getBoundingClientRect().width})")
            audience["after_stop"] = audience["received"] - at_stop
        page.update(shots=shots, errors=errors, mic_on=mic_on)
    finally:
        livenodes.STOP.set()
        show.join()
        b.close()
    return box["r"], tmp_path / "out", page, audience


def compare(out: Path, y: np.ndarray, score: Path, model):
    """The recorded face against offline predictions.

    Returns (channel names, the recorded face, the offline face of the take (the samples the
    loop received), the offline face of the WAV placed where the take heard it, the frames
    compared, per-channel correlations, fps, the fake device's gain)."""
    import soundfile as sf

    from kagura.nodes.audio.song import read_midi
    from kagura.nodes.face.capture import read_usd_weights
    from kagura.nodes.face.singing import predict_singing

    song = read_midi(score)  # what the graph read (a MIDI file keeps tempi in whole microseconds)
    fps, names, live, _ = read_usd_weights(out / "face.usda")
    take, sr = sf.read(out / "take.wav", dtype="float32")
    ch, on_take = predict_singing(model, take, sr, song, threads=1)
    # the fake device loops the file from wherever it was, and a starved browser (this 2-core
    # machine under load) skips stretches of it or delivers nothing for a while (which the
    # server fills with silence): the WAV is laid where the take heard it, each WINDOW of
    # heard audio by its own offset in the looped file (the song's clock is the stream's, so
    # the WAV must sit where the take heard it)
    runs = heard_runs(take, sr)
    placed = np.zeros_like(take)
    for r0, r1 in runs:
        place_run(take[r0:r1], y, placed[r0:r1], int(WINDOW_S * sr))
    inside = np.concatenate([np.arange(r0, r1) for r0, r1 in runs])
    gain = float(take[inside] @ placed[inside] / (placed[inside] @ placed[inside]))
    ch2, on_wav = predict_singing(model, placed * np.float32(gain), sr, song, threads=1)
    idx = [ch.index(c) for c in names]
    live_c, take_c, wav_c = live, on_take[:, idx], on_wav[:, [ch2.index(c) for c in names]]
    # the frames whose audio is the microphone's, half a second in from either end of a run
    # (the network's state and the analysis window carry the silence around it)
    frames = np.concatenate([np.arange(int(np.ceil(r0 / sr * fps)) + int(fps // 2),
                                       min(int(r1 / sr * fps) - int(fps // 2), len(live_c))) for r0, r1 in runs])
    a, b = live_c[frames], wav_c[frames]
    moving = b.std(0) > 1e-3
    corr = np.array([np.corrcoef(a[:, j], b[:, j])[0, 1] for j in np.flatnonzero(moving)])
    return names, live_c, take_c, (runs, len(frames)), corr, fps, gain


def place_run(seg: np.ndarray, y: np.ndarray, out: np.ndarray, win: int) -> None:
    """Lay the looped file `y` into `out` where the run of heard audio `seg` has it.

    Window by window: a window continues the file where the last one ended unless the file
    elsewhere matches it better (the browser skipped audio there); a quiet window (under a
    quarter of the run's RMS) says nothing and continues; quiet windows before the first
    telling one are laid back from it.
    """
    from scipy.signal import fftconvolve

    loop3 = np.tile(y, 3)
    quiet = 0.25 * float(np.sqrt(np.mean(seg ** 2)))
    corr = lambda a, j: float(np.corrcoef(a, loop3[j:j + len(a)])[0, 1])  # noqa: E731
    starts, j, first = list(range(0, len(seg), win)), None, None
    offsets = [None] * len(starts)
    for k, w0 in enumerate(starts):
        a = seg[w0:w0 + win]
        if np.sqrt(np.mean(a ** 2)) >= quiet:
            jg = int(np.argmax(fftconvolve(loop3[:len(y) + len(a)], a[::-1], mode="valid")))
            if j is None or corr(a, jg) > corr(a, j) + 0.01:
                j = jg
            first = k if first is None else first
        offsets[k] = j
        if j is not None:
            j = (j + len(a)) % len(y)
    if first is None:
        return
    for k in range(first - 1, -1, -1):
        offsets[k] = (offsets[k + 1] - len(seg[starts[k]:starts[k] + win])) % len(y)
    for w0, j in zip(starts, offsets):
        n = len(seg[w0:w0 + win])
        out[w0:w0 + n] = loop3[j:j + n]


def heard_runs(take: np.ndarray, sr: int, *, min_s: float = 2.0, gap_s: float = 0.05) -> list[tuple[int, int]]:
    """[start, end) samples of the runs of microphone audio in a take: no exact-zero stretch
    (silence the server filled in) longer than `gap_s` inside, `min_s` long at least."""
    zero = np.concatenate([[True], take == 0, [True]])
    starts, ends = np.flatnonzero(~zero[1:-1] & zero[:-2]), np.flatnonzero(~zero[1:-1] & zero[2:]) + 1
    runs = []
    for s0, e0 in zip(starts, ends):
        if runs and s0 - runs[-1][1] < gap_s * sr:
            runs[-1][1] = e0
        else:
            runs.append([s0, e0])
    return [(int(a), int(b)) for a, b in runs if b - a >= min_s * sr]


def test_the_face_leaves_as_its_audio_arrives_not_at_the_next_frame(voice, causal_model, tmp_path, cache_dir):
    """A page (a Python client) sings 3 s into a show whose loop ticks at only 4 fps, with the
    causal model: with the predictor at once (view.microphone's default) every face frame (30 a
    second) comes back about the model's half window plus a block after its audio, not at the
    250-ms ticks, and the recorded stage is the offline prediction of the take; with
    ``at_once: false`` the frames wait for the ticks, and the pages get each tick's newest alone."""
    import soundfile as sf

    from kagura.nodes.audio.song import read_midi
    from kagura.nodes.face.capture import read_usd_weights
    from kagura.nodes.face.singing import predict_singing
    from tests.live.probe import free_port

    from . import livenodes

    from kagura.nodes.face.singing import StreamingSingingPredictor

    model = causal_model
    _, y, song, _ = voice
    window_ms = StreamingSingingPredictor(model, song).latency_s * 1000     # 21.3
    got = {}
    for at_once in (True, False):
        tmp = tmp_path / str(at_once)
        tmp.mkdir()
        port = free_port()
        show, box = start_show(tmp, port, model, song, cache_dir, at_once=at_once, fps=4.0)
        try:
            wait_listening(port, 120)
            lat = python_page(port, y, 3.0)["lat"]
        finally:
            livenodes.STOP.set()
            show.join()
        assert box["r"].ok, box["r"].error
        got[at_once] = lat
        if at_once:
            take, sr = sf.read(tmp / "out" / "take.wav", dtype="float32")
            ch, off = predict_singing(model, take, sr, read_midi(tmp / "score.mid"), threads=1)
            _, names, live, _ = read_usd_weights(tmp / "out" / "face.usda")
            n = min(len(live), len(off))
            assert n > 3 * 30
            np.testing.assert_allclose(live[:n], off[:n, [ch.index(c) for c in names]], atol=ATOL)
    # at once: 21.3 ms of window, under 5.3 ms of block, about a millisecond of work (27 ms
    # measured at load 7), and nearly all of the 90 frames reach the page (messages that a
    # stalled machine delivers together make one face, the newest); at the ticks a frame would
    # wait up to 250 ms, and 7 of every 8 frames never reach the page (the tick sends its newest)
    assert len(got[True]) > 60 and np.median(got[True]) < window_ms + 40, (len(got[True]), np.median(got[True]))
    assert len(got[False]) <= 3.5 * 4 + 2, len(got[False])


def test_the_page_microphone_animates_the_face_and_its_stop_leaves_the_show_on(browser_factory, voice, model,
                                                                                tmp_path, cache_dir):
    from kagura.nodes.usd.stage import validate_stage

    wav, y, song, name = voice
    r, out, page, audience = run_show(browser_factory, voice, model, tmp_path, cache_dir, sing_s=VOICE_S + 1.5,
                                      after_s=2.0)
    assert r.ok, r.error
    assert "the test ended the show" in r.stop_reason and validate_stage(out / "face.usda") == []
    assert not page["errors"]
    assert page["mic_on"]["sr"] == SR and page["mic_on"]["blocks"] > 50   # Chromium gave the model's rate

    # the live recording is the offline prediction of the very samples the loop received
    names, live, on_take, (runs, n_cmp), corr, fps, gain = compare(out, y, tmp_path / "score.mid", model)
    n = min(len(live), len(on_take))
    assert n >= (VOICE_S + 3) * fps
    np.testing.assert_allclose(live[:n], on_take[:n], atol=ATOL)
    # ... and, aligned, follows the offline prediction of the WAV the fake microphone played
    print(f"\n{name}: {n_cmp} frames compared in {len(runs)} run(s) of heard audio "
          f"{[(round(a / SR, 2), round(b / SR, 2)) for a, b in runs]} s (fake device gain {gain:.3f}); correlation of "
          f"{len(corr)} moving channels: median {np.median(corr):.3f}, min {corr.min():.3f}")
    assert n_cmp > 3 * fps
    if "real voice" in name:
        assert np.median(corr) > MIN_CORR and corr.min() > MIN_CORR_ANY, corr

    # the face moved on the performer page (weights and pixels), the audience page drew it too
    w = np.array([h[2] for h in page["history"] if h[4]], dtype=float)
    assert len(w) > 30 and w.std(0).max() > 50      # 1/1000 units: a weight moved by more than 0.05
    assert len(set(page["shots"])) == 3 and page["drawn"] > 30
    assert audience["drawn"] > 30 and audience["box"] > 100
    # the microphone stopped: the pages show the neutral face and the show went on (2 s of frames)
    assert audience["mic"] is False and audience["neutral"] and audience["after_stop"] > 30
    lat = np.array(page["lat"])
    print(f"audio-in (page) to face-out (page) latency over {len(lat)} frames: p50 {np.percentile(lat, 50):.1f} ms, "
          f"p99 {np.percentile(lat, 99):.1f} ms")
    assert len(lat) > 100 and np.percentile(lat, 50) > 0


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q", "-s", "-p", "no:cacheprovider"]))
