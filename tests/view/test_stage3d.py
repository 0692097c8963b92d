"""The 3D stage (stage3d.js, issue 16) in a real headless Chromium on SwiftShader's WebGL2: the
three views render, change with the show, follow a MIDI crossfader move sent through the live
graph, and fall back to the 2D stick figures when WebGL is missing.

    .venv/bin/python tests/view/test_stage3d.py --png docs/img/stage3d.png [--seconds 6] [--json out.json]

writes the docs' screenshot and measures how often the 3D stage draws against the 2D page.
"""
import io
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from kagura.runner import StopLive, node

REPO = Path(__file__).resolve().parents[2]
if __name__ == "__main__":
    sys.path.insert(0, str(REPO))
from tests.view.frames import DemoSet  # noqa: E402

from tests.view.conftest import CHROMIUM, launch  # noqa: E402,F401
# SwiftShader's WebGL2 (docs/live_view.md); --disable-webgl is a browser without it
GL_ARGS = ["--no-sandbox", "--use-angle=swiftshader"]
NO_GL_ARGS = GL_ARGS + ["--disable-webgl"]
MAPPING = REPO / "graphs" / "controllers" / "ddj.yaml"
VIEWS = ("A", "mix", "B")


_launch = launch


@pytest.fixture(scope="module")
def browser(playwright):
    b = _launch(playwright, GL_ARGS)
    yield b
    b.close()


@pytest.fixture(scope="module")
def frames():
    ds = DemoSet()  # A plays, B is cued and plays, the crossfader moves from frame 60
    return [ds.frame() for _ in range(150)]


def open_page(browser, url):
    page = browser.new_page(viewport={"width": 1280, "height": 720})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    page.wait_for_function("window.kaguraStage3d !== undefined", timeout=30000)
    return page, errors


def wait_rendered(page, seq, keys=VIEWS):
    """Until every view in `keys` has drawn frame `seq` or a later one."""
    page.wait_for_function("([s, keys]) => keys.every(k => window.kaguraStage3d.views[k].seq >= s)",
                           arg=[seq, list(keys)], timeout=30000)


def pixels(page, key) -> np.ndarray:
    """(H, W, 3) int RGB of view `key` as the screen shows it (the composited page)."""
    from PIL import Image

    png = page.locator(f"#gl-{key}").screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def figure(img, key) -> np.ndarray:
    """(H, W) bool: the lit character, told from the floor, the grid and the beat flash by its
    colour (teal deck A, amber deck B, the mix near white; the flash is red or blue)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    if key == "A":
        return (g > r + 50) & (b > r + 40) & (g > 80)
    if key == "B":
        return (r > b + 80) & (g > b + 30) & (r > 120)
    return (np.minimum(np.minimum(r, g), b) > 110) & (np.ptp(img, axis=-1) < 60)


def flat_lit(page) -> list:
    """Pixels drawn on each view's 2D canvas (the stick figures), deck A, mix, deck B."""
    return page.evaluate("""(keys) => keys.map(k => {
        const c = document.getElementById('cv-' + k), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i]) n++; return n; })""", list(VIEWS))


def iou(a, b) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def test_three_webgl_views_render_and_change_between_frames(browser, frames):
    from kagura.nodes.view.server import ViewServer

    with ViewServer(port=0) as view:
        page, errors = open_page(browser, view.url)
        assert page.evaluate("window.kaguraStage3d.active"), page.evaluate("window.kaguraStage3d.reason")
        gl = page.evaluate("""(keys) => keys.map(k => {
            const g = document.getElementById('gl-' + k).getContext('webgl2');
            return [g instanceof WebGL2RenderingContext && !g.isContextLost(),
                    getComputedStyle(document.getElementById('cv-' + k)).display];
        })""", list(VIEWS))
        assert gl == [[True, "none"]] * 3  # a live WebGL2 context per view; the 2D canvases hidden
        wait_rendered(page, view.publish(frames[30]))
        before = {k: pixels(page, k) for k in VIEWS}
        figs = {k: figure(before[k], k) for k in VIEWS}
        for k in VIEWS:
            assert figs[k].sum() > 1500, (k, figs[k].sum())  # each character drawn, in its colour
        assert figure(before["A"], "B").sum() == 0 and figure(before["B"], "A").sum() == 0

        def show():  # half a second of the show at 60 Hz, as the live loop publishes
            start = time.perf_counter()
            for k, f in enumerate(frames[31:61]):
                seq = view.publish(f)
                time.sleep(max(0.0, start + (k + 1) / 60 - time.perf_counter()))
            return seq

        wait_rendered(page, show())
        after = {k: pixels(page, k) for k in VIEWS}
        print("\n" + "; ".join(f"{k}: figure {figs[k].sum()} px, {(np.abs(after[k] - before[k]).max(axis=-1) > 24).mean():.3f} "
                               f"of the view changed, figure IoU {iou(figure(after[k], k), figs[k]):.2f}" for k in VIEWS))
        for k in VIEWS:
            changed = np.abs(after[k] - before[k]).max(axis=-1) > 24
            # the dancers moved: pixels changed, and the figure itself is another shape
            assert changed.mean() > 0.005, (k, changed.mean())
            assert iou(figure(after[k], k), figs[k]) < 0.9, k
        st = page.evaluate("window.kaguraStage3d.views.mix.renders")
        assert st >= 2
        assert not errors
        page.close()


def test_orbit_drag_turns_the_camera(browser, frames):
    from kagura.nodes.view.server import ViewServer

    with ViewServer(port=0) as view:
        page, errors = open_page(browser, view.url)
        seq = view.publish(frames[20])
        wait_rendered(page, seq)
        cam0 = page.evaluate("window.kaguraStage3d.views.mix.camera.position.toArray()")
        img0 = figure(pixels(page, "mix"), "mix")
        box = page.locator("#gl-mix").bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        n0 = page.evaluate("window.kaguraStage3d.views.mix.renders")
        page.mouse.move(x, y)
        page.mouse.down()
        for i in range(1, 11):
            page.mouse.move(x + 18 * i, y)
        page.mouse.up()
        # the drag alone redraws the view (no new frame came)
        page.wait_for_function("n => window.kaguraStage3d.views.mix.renders > n", arg=n0, timeout=10000)
        cam1 = page.evaluate("window.kaguraStage3d.views.mix.camera.position.toArray()")
        img1 = figure(pixels(page, "mix"), "mix")
        tgt = page.evaluate("window.kaguraStage3d.views.mix.controls.target.toArray()")
        r0, r1 = np.subtract(cam0, tgt), np.subtract(cam1, tgt)
        turn = np.degrees(np.arccos(np.dot(r0, r1) / np.linalg.norm(r0) / np.linalg.norm(r1)))
        print(f"\norbit drag: camera turned {turn:.0f} degrees, figure IoU {iou(img0, img1):.2f}")
        assert turn > 20 and np.linalg.norm(r0) == pytest.approx(np.linalg.norm(r1), rel=1e-6)
        assert iou(img0, img1) < 0.9  # the character seen from another side
        assert not errors
        page.close()


def test_without_webgl_the_2d_stick_figures_draw(playwright, frames):
    from kagura.nodes.view.server import ViewServer

    b = _launch(playwright, NO_GL_ARGS)
    try:
        with ViewServer(port=0) as view:
            page, errors = open_page(b, view.url)
            seq = view.publish(frames[60])
            page.wait_for_function("s => window.kaguraView.stats.lastDrawnSeq >= s", arg=seq, timeout=30000)
            assert page.evaluate("[window.kaguraStage3d.active, window.kaguraStage3d.reason]") == [False, "no WebGL2"]
            assert page.evaluate("document.querySelectorAll('canvas.gl').length") == 0
            lit = flat_lit(page)
            assert all(n > 2000 for n in lit), lit
            assert not errors
            page.close()
    finally:
        b.close()


def test_a_lost_webgl_context_falls_back_to_the_2d_figures(browser, frames):
    from kagura.nodes.view.server import ViewServer

    with ViewServer(port=0) as view:
        page, errors = open_page(browser, view.url)
        wait_rendered(page, view.publish(frames[40]))
        assert flat_lit(page) == [0, 0, 0]  # hidden and never drawn while the 3D stage runs
        page.evaluate("window.kaguraStage3d.views.B.renderer.getContext().getExtension('WEBGL_lose_context').loseContext()")
        page.wait_for_function("!window.kaguraStage3d.active", timeout=10000)
        assert "context lost (B)" in page.evaluate("window.kaguraStage3d.reason")
        seq = view.publish(frames[41])
        page.wait_for_function("s => window.kaguraView.stats.lastDrawnSeq >= s", arg=seq, timeout=30000)
        lit = flat_lit(page)
        assert all(n > 2000 for n in lit), lit
        shown = page.evaluate("(keys) => keys.map(k => [getComputedStyle(document.getElementById('cv-' + k)).display, "
                              "getComputedStyle(document.getElementById('gl-' + k)).display])", list(VIEWS))
        assert shown == [["block", "none"]] * 3
        assert not errors
        page.close()


def test_the_audience_view_renders_the_mix_alone_full_screen(browser, frames):
    from kagura.nodes.view.server import ViewServer

    with ViewServer(port=0) as view:
        page, errors = open_page(browser, view.audience_url)
        wait_rendered(page, view.publish(frames[50]), ["mix"])
        box = page.locator("#gl-mix").bounding_box()
        assert box["width"] >= 1270 and box["height"] >= 710
        assert page.evaluate("[window.kaguraStage3d.views.A.renders, window.kaguraStage3d.views.B.renders]") == [0, 0]
        assert figure(pixels(page, "mix"), "mix").sum() > 5000
        assert not errors
        page.close()


CMU = REPO / ".." / "shared" / "data" / "bvh" / "cmu_005_02.bvh"


@pytest.mark.skipif(not CMU.exists(), reason="needs the shared CMU BVH (../shared/data/bvh)")
def test_a_captured_100_joint_skeleton_gets_thin_fingers_and_both_sides(browser, frames):
    """The CMU capture's CC_Base skeleton (fingers, twist and face bones; sides spelled _L_/_R_)."""
    from kagura.nodes.motion.bvh import read_bvh
    from kagura.nodes.motion.skeleton import pose_positions
    from kagura.nodes.view.server import ViewServer

    d = read_bvh(CMU)
    pos = (pose_positions(d["parents"], d["offsets"], d["root_translation"][0], d["rotations"][0]) + d["offsets"][0]) * 0.01
    f = dict(frames[10], joints=list(d["joint_names"]), parents=[int(p) for p in d["parents"]], mix=pos,
             decks={"A": dict(frames[10]["decks"]["A"], positions=pos), "B": None})
    with ViewServer(port=0) as view:
        page, errors = open_page(browser, view.url)
        wait_rendered(page, view.publish(f), ["A", "mix"])
        bones = page.evaluate("""() => { const v = window.kaguraStage3d.views.mix, names = window.kaguraView.state.skel.names;
            return v.man.bones.map(b => [names[b.j], b.r, b.mesh.material.color.getHex()]); }""")
        assert len(bones) == 99
        r = {n: rad for n, rad, _ in bones}
        colour = {n: c for n, _, c in bones}
        assert r["CC_Base_L_Index2"] < 0.01 and r["CC_Base_R_Thumb3"] < 0.01 and r["CC_Base_L_Eye"] < 0.01
        assert r["CC_Base_Spine02"] > r["CC_Base_L_Forearm"] > r["CC_Base_L_Hand"] > r["CC_Base_L_Mid1"]
        assert colour["CC_Base_L_Forearm"] != colour["CC_Base_R_Forearm"]  # the right side darker
        assert figure(pixels(page, "mix"), "mix").sum() > 1500
        assert not errors
        page.close()


# ------------------------------------------------------------------ the live graph, MIDI in
STOP = threading.Event()


@node("test_stage3d.until", version=1, output="frames")
class Until:
    """Test only: ends the live loop when the test sets STOP."""

    def __init__(self):
        self.n = 0

    def tick(self, t: float, events: list, frame: dict) -> int:
        if STOP.is_set():
            raise StopLive("the stage3d test is done")
        self.n += 1
        return self.n


def test_a_midi_crossfader_move_changes_the_centre_view(browser, tmp_path, dance_live_cache):
    """dance_live.yaml in real time, MIDI over a socket: deck B loaded with another dance, both
    decks paused, the crossfader (CC 31, channel 7) from A to B turns the mix into B's pose."""
    import mido

    from kagura.runner.api import open_cache
    from kagura.runner.live import run_live
    from kagura.runner.spec import load_graph
    from tests.live.probe import cc, dance_live_with, free_port, press
    from tests.support.warm import warm_cache

    midi_port, view_port = free_port(), free_port()
    g = load_graph(dance_live_with("{type: test_stage3d.until, inputs: {frame: mixer.frame}}", tmp_path / "g.yaml"),
                   {"midi": f"socket:127.0.0.1:{midi_port}", "mapping": str(MAPPING), "view_port": view_port},
                   out_dir=tmp_path / "out")
    cache = open_cache(warm_cache(dance_live_cache, tmp_path / "cache"))  # the session's batch part, copied
    STOP.clear()
    result = {}
    th = threading.Thread(target=lambda: result.setdefault("r", run_live(g, cache, duration=300.0, realtime=True)))
    th.start()
    try:
        deadline = time.time() + 240  # the rest of the batch part (the set's music and its grid) runs first
        while True:
            try:
                ctl = mido.sockets.connect("127.0.0.1", midi_port)
                break
            except OSError:
                assert th.is_alive() and time.time() < deadline, result
                time.sleep(0.1)
        page, errors = open_page(browser, f"http://127.0.0.1:{view_port}/")
        assert page.evaluate("window.kaguraStage3d.active")
        state = "window.kaguraView.state.frame"

        def until(cond, arg=None):
            page.wait_for_function(f"a => {state} && ({cond})", arg=arg, timeout=30000)
            seq = page.evaluate(f"{state}.seq")
            wait_rendered(page, seq, ["mix"])
            return seq

        no_clip = page.locator("#col-B .label", has_text="NO CLIP")
        wait_rendered(page, until(f"!{state}.decks.B.clip"), ["B"])  # the graph starts with deck A only
        assert no_clip.is_visible()
        ctl.send(press(2, channel=9))  # pad 3 of deck B: load library clip 2 (wave)
        ctl.send(cc(31, 0, channel=6))
        seq = until(f"{state}.decks.B.clip && {state}.decks.B.clip !== {state}.decks.A.clip && {state}.x === 0")
        wait_rendered(page, seq, ["B"])
        assert not no_clip.is_visible() and figure(pixels(page, "B"), "B").sum() > 1500
        assert not page.evaluate(f"{state}.decks.A.playing || {state}.decks.B.playing")
        x0 = pixels(page, "mix")
        s = page.evaluate(f"{state}.seq")
        until(f"{state}.seq > a + 20", s)  # a third of a second on: same poses, the beat flash moved on
        x0_again = pixels(page, "mix")
        ctl.send(cc(31, 127, channel=6))
        until(f"{state}.x === 1")
        x1 = pixels(page, "mix")
        same, moved = iou(figure(x0, "mix"), figure(x0_again, "mix")), iou(figure(x0, "mix"), figure(x1, "mix"))
        print(f"\nmix figure overlap (IoU): same crossfader {same:.3f}, after the crossfader A -> B {moved:.3f}; "
              f"pixels changed {(np.abs(x1 - x0).max(axis=-1) > 24).mean():.3f} of the view")
        assert figure(x0, "mix").sum() > 1500 and figure(x1, "mix").sum() > 1500
        assert same > 0.95 and moved < 0.8 and moved < same - 0.15
        assert not errors
        page.close()
        ctl.close()
    finally:
        STOP.set()
        th.join(60)
    r = result["r"]
    assert r.ok, (r.error, r.traceback)
    assert r.stop_reason.startswith("stopped by") and "stage3d test is done" in r.stop_reason


def _publish(view, ds, seconds):
    """Publish the demo set's frames at 60 Hz for `seconds`; the last seq."""
    start, k, seq = time.perf_counter(), 0, 0
    while time.perf_counter() - start < seconds:
        seq = view.publish(ds.frame())
        k += 1
        time.sleep(max(0.0, start + k / 60 - time.perf_counter()))
    return seq


def bench_args(doc, argv):
    """The options of this file's and test_skinned.py's main: --png, --seconds, --disable-gpu, --json."""
    import argparse

    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--png", default=None, help="performer page screenshot, 1280x720, mid-crossfade")
    ap.add_argument("--seconds", type=float, default=6.0, help="seconds of 60 Hz frames per page when measuring")
    ap.add_argument("--disable-gpu", action="store_true", help="software compositing (WebGL stays, on SwiftShader)")
    ap.add_argument("--json", default=None)
    return ap.parse_args(argv)


def main(argv=None) -> int:
    """The docs' screenshot of the 3D stage (--png) and its drawing rate against the 2D page in
    the same browser and run (--seconds per page), as a table and --json."""
    import json
    import os

    from playwright.sync_api import sync_playwright

    from kagura.nodes.view.server import ViewServer

    a = bench_args(main.__doc__, argv)
    out = {}
    with ViewServer(port=0) as view, sync_playwright() as p:
        b = _launch(p, GL_ARGS + (["--disable-gpu"] if a.disable_gpu else []))
        if a.png:
            ds = DemoSet()
            page = b.new_page(viewport={"width": 1280, "height": 720})
            page.goto(view.url)
            page.wait_for_function("window.kaguraStage3d && window.kaguraStage3d.active", timeout=30000)
            seq = _publish(view, ds, 130 / 60)  # mid-crossfade, both decks dancing
            wait_rendered(page, seq)
            page.wait_for_function("s => window.kaguraView.stats.lastDrawnSeq >= s", arg=seq, timeout=30000)
            time.sleep(1.2)  # the status line's once-a-second update
            page.screenshot(path=a.png)
            page.close()
            print(f"wrote {a.png}")
        # the 2D page first (the baseline), then the 3D stage, each on a fresh demo set
        for name, query, drawn in (("2d", "?stage=2d", "window.kaguraView.stats.drawn"),
                                   ("3d", "", "window.kaguraStage3d.views.mix.renders")):
            page = b.new_page(viewport={"width": 1280, "height": 720})
            page.goto(view.url + query)
            page.wait_for_function("window.kaguraStage3d !== undefined", timeout=30000)
            ds = DemoSet()
            _publish(view, ds, 1.0)  # warm up: the module, the contexts, the shaders
            n0 = page.evaluate(f"[{drawn}, performance.now(), window.kaguraView.stats.received]")
            _publish(view, ds, a.seconds)
            n1 = page.evaluate(f"[{drawn}, performance.now(), window.kaguraView.stats.received]")
            secs = (n1[1] - n0[1]) / 1000
            out[f"stage{name}_drawn_fps"] = round((n1[0] - n0[0]) / secs, 2)
            out[f"stage{name}_received_fps"] = round((n1[2] - n0[2]) / secs, 2)
            if name == "3d":
                out["stage3d_render_ms_ema_all_views"] = round(page.evaluate("window.kaguraStage3d.stats.renderMs"), 2)
                out["stage3d_webgl_renderer"] = page.evaluate("""(() => { const g = window.kaguraStage3d.views.mix.renderer.getContext();
                    const e = g.getExtension('WEBGL_debug_renderer_info'); return e ? g.getParameter(e.UNMASKED_RENDERER_WEBGL) : ''; })()""")
            page.close()
        b.close()
    out["stage3d_over_stage2d_drawn_ratio"] = round(out["stage3d_drawn_fps"] / max(out["stage2d_drawn_fps"], 1e-9), 3)
    out["load_average_1min"] = round(os.getloadavg()[0], 2)
    out["software_compositing"] = bool(a.disable_gpu)
    print(f"{'page':<10}{'drawn fps':>10}{'received fps':>14}")
    for name in ("2d", "3d"):
        print(f"{name:<10}{out[f'stage{name}_drawn_fps']:>10.1f}{out[f'stage{name}_received_fps']:>14.1f}")
    print(f"3D / 2D drawn: {out['stage3d_over_stage2d_drawn_ratio']:.2f}; 3D render (three views, EMA) "
          f"{out['stage3d_render_ms_ema_all_views']:.1f} ms on {out['stage3d_webgl_renderer']}; load {out['load_average_1min']}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
