"""The DanceDJ page in a real headless Chromium: it connects, draws what the frames say.

These tests check the 2D page (``?stage=2d``: the stick figures stage3d.js falls back to);
tests/view/test_stage3d.py checks the 3D stage, test_mic.py the microphone and the face."""
import math
import statistics
import threading
import time
from pathlib import Path

import pytest

from kagura.nodes.view.server import ViewServer

from .frames import DemoSet

from tests.view.conftest import CHROMIUM, launch  # noqa: E402,F401
# The page draws on 2D canvases only. --disable-gpu gives headless Chromium its software
# compositor (what a machine without a GPU uses); SwiftShader's emulated GPU compositing
# draws this page at a few frames per second on a 2-core machine (docs/live_view.md).
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--disable-gpu"]
#: the 2D stick figures (without it, stage3d.js draws the characters in WebGL where it can)
TWO_D = "?stage=2d"
TEAL, AMBER = (0x2E, 0xC4, 0xB6), (0xFF, 0xB0, 0x20)

# the page's colour scale (view.js STOPS), recomputed here to check the page applied the costs
STOPS = [(0.0, (40, 100, 255)), (0.5, (150, 70, 200)), (1.0, (255, 50, 40))]


def cost_rgb(v):
    v = min(1.0, max(0.0, v))
    (a, ca), (b, cb) = (STOPS[0], STOPS[1]) if v <= 0.5 else (STOPS[1], STOPS[2])
    u = (v - a) / (b - a)
    return tuple(int(math.floor(c + (d - c) * u + 0.5)) for c, d in zip(ca, cb))


@pytest.fixture(scope="module")
def browser(playwright):
    b = launch(playwright, ARGS)
    yield b
    b.close()


@pytest.fixture
def view():
    with ViewServer(port=0) as v:
        yield v


BAD = {"do": "cue", "deck": "Q", "target": 3}
ACTIONS = {0: [{"do": "load", "deck": "A", "clip": "bounce"}, {"do": "play", "deck": "A"}, {"do": "sync", "deck": "A"},
               {"do": "load", "deck": "B", "clip": "wave"}],
           20: [{"do": "cue", "deck": "B", "target": "best"}, {"do": "play", "deck": "B"}],
           30: [{"do": "crossfader", "value": 0.6, "over": 1.0}],
           100: [BAD]}


@pytest.fixture(scope="module")
def frames():
    ds = DemoSet(actions=ACTIONS)
    return [ds.frame() for _ in range(240)]


SIGNATURE = """(id) => {
  const c = document.getElementById(id), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let h = 0, lit = 0, teal = 0, amber = 0;
  const near = (i, r, g, b) => Math.abs(d[i] - r) < 14 && Math.abs(d[i + 1] - g) < 14 && Math.abs(d[i + 2] - b) < 14;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i + 3] === 0) continue;
    lit++; h = (h * 31 + d[i] * 7 + d[i + 1] * 13 + d[i + 2] + i) | 0;
    if (near(i, 0x2e, 0xc4, 0xb6)) teal++;
    if (near(i, 0xff, 0xb0, 0x20)) amber++;
  }
  return {h, lit, teal, amber, w: c.width};
}"""


def show(page, view, frame):
    """Publish one frame and wait until the page has drawn it."""
    seq = view.publish(frame)
    page.wait_for_function("s => window.kaguraView && window.kaguraView.stats.lastDrawnSeq >= s", arg=seq, timeout=10000)
    return seq


def test_page_draws_three_characters_and_shows_the_frame(browser, view, frames):
    page = browser.new_page(viewport={"width": 1280, "height": 720})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(view.url + TWO_D)
    f = frames[60]
    show(page, view, f)
    sig = {k: page.evaluate(SIGNATURE, f"cv-{k}") for k in ("A", "mix", "B")}
    # three different pictures, each deck in its colour, the mix in neither
    assert len({s["h"] for s in sig.values()}) == 3 and all(s["lit"] > 2000 for s in sig.values())
    assert sig["A"]["teal"] > 1000 and sig["A"]["amber"] == 0
    assert sig["B"]["amber"] > 1000 and sig["B"]["teal"] == 0
    assert sig["mix"]["teal"] == 0 and sig["mix"]["amber"] == 0
    # a later frame, other poses: every column changes
    show(page, view, frames[90])
    sig2 = {k: page.evaluate(SIGNATURE, f"cv-{k}") for k in ("A", "mix", "B")}
    assert all(sig2[k]["h"] != sig[k]["h"] for k in sig)

    f = frames[90]
    for k in "AB":
        d = f["decks"][k]
        box = page.locator(f"#info-{k}")
        assert box.locator(".clip").inner_text() == d["clip"]
        assert box.locator(".bpm").inner_text() == f"{d['bpm']:.1f}"
        assert box.locator(".beat").inner_text() == f"beat {round(d['beat'], 3):.1f} / {d['n_beats']}"
        assert ("on" in box.locator(".badge.play").get_attribute("class")) == d["playing"]
        assert ("on" in box.locator(".badge.sync").get_attribute("class")) == d["synced"]
        # the timeline: one cell per beat, coloured by the frame's E_trans costs, best cue marked
        cells = page.evaluate("""(k) => [...document.querySelectorAll(`#tl-${k} .cell`)].map(
            c => getComputedStyle(c).backgroundColor)""", k)
        assert len(cells) == d["n_beats"] == len(d["timeline"])
        want = ["rgb({}, {}, {})".format(*cost_rgb(round(v, 3))) for v in d["timeline"]]
        assert cells == want
        assert len(set(cells)) > 3  # a real spread of colours, not one flat bar
        best = page.evaluate("(k) => [...document.querySelectorAll(`#tl-${k} .cell.best`)].map(c => +c.dataset.beat)", k)
        assert best == [f["best_cue"][k]]
        assert box.locator(".cue").inner_text() == f"CUE {f['best_cue'][k]}"
    lit = page.evaluate("[...document.querySelectorAll('#beatbars .bar')].map(b => b.classList.contains('lit'))")
    assert lit == [i == math.floor(round(f["master"]["beat"], 3)) % 4 for i in range(4)]
    knob = page.evaluate("document.querySelector('#xfader .knob').style.left")
    assert float(knob.rstrip("%")) == pytest.approx(100 * f["crossfader"], abs=0.1)
    assert page.locator("#status").inner_text().startswith("live")
    assert not errors
    page.close()


def test_rejected_action_is_flashed(browser, view, frames):
    page = browser.new_page(viewport={"width": 1280, "height": 720})
    page.goto(view.url + TWO_D)
    show(page, view, frames[99])
    assert "on" not in (page.locator("#flash").get_attribute("class") or "")
    assert frames[100]["errors"] and "no deck 'Q'" in frames[100]["errors"][0]
    # the rejecting frame and, at once, the next ones: a browser that skips it still flashes
    for f in frames[100:104]:
        seq = view.publish(f)
    page.wait_for_function("s => window.kaguraView.stats.lastDrawnSeq >= s", arg=seq, timeout=10000)
    page.wait_for_function("document.querySelector('#flash').classList.contains('on')", timeout=5000)
    assert "no deck 'Q'" in page.locator("#flash").inner_text()
    page.close()


def test_audience_mode_shows_only_the_mix_full_screen(browser, view, frames):
    page = browser.new_page(viewport={"width": 1280, "height": 720})
    page.goto(view.audience_url + "&" + TWO_D[1:])
    show(page, view, frames[60])
    for sel in ("header", "footer", "#col-A", "#col-B", "#tl-A", "#beatbars"):
        assert not page.locator(sel).is_visible(), sel
    box = page.locator("#cv-mix").bounding_box()
    assert box["width"] >= 1270 and box["height"] >= 710
    sig = page.evaluate(SIGNATURE, "cv-mix")
    assert sig["lit"] > 5000 and sig["teal"] == 0 and sig["amber"] == 0
    page.close()


def test_frame_rate_in_the_browser_and_a_closed_tab_does_not_block(browser, view, frames):
    """60 Hz publishing to a performer tab and an audience tab; then one tab closes."""
    pages = [browser.new_page(viewport={"width": 1280, "height": 720}) for _ in range(2)]
    pages[0].goto(view.url + TWO_D)
    pages[1].goto(view.audience_url + "&" + TWO_D[1:])
    deadline = time.time() + 10
    while view.clients < 2 and time.time() < deadline:
        time.sleep(0.01)
    assert view.clients == 2
    cost, stop = [], threading.Event()

    def loop():  # a 60 Hz live loop, paced like the runner's
        start, k = time.perf_counter(), 0
        while not stop.is_set():
            t0 = time.perf_counter()
            view.publish(frames[k % len(frames)])
            cost.append(time.perf_counter() - t0)
            k += 1
            time.sleep(max(0.0, start + k / 60 - time.perf_counter()))

    th = threading.Thread(target=loop)
    th.start()
    try:
        time.sleep(1.0)
        s0 = [p.evaluate("({...window.kaguraView.stats, now: performance.now()})") for p in pages]
        time.sleep(3.0)
        s1 = [p.evaluate("({...window.kaguraView.stats, now: performance.now()})") for p in pages]
        rates = [((b["received"] - a["received"]) * 1000 / (b["now"] - a["now"]),
                  (b["drawn"] - a["drawn"]) * 1000 / (b["now"] - a["now"])) for a, b in zip(s0, s1)]
        n_before = len(cost)
        pages[1].close()
        time.sleep(1.0)
        gone_ok = view.clients == 1
        after = cost[n_before:]
    finally:
        stop.set()
        th.join()
    st = view.stats()
    print(f"\nbrowser: performer received {rates[0][0]:.1f} fps, drew {rates[0][1]:.1f} fps; audience received "
          f"{rates[1][0]:.1f}, drew {rates[1][1]:.1f}; publish median {statistics.median(cost) * 1e3:.3f} ms, "
          f"max {max(cost) * 1e3:.2f} ms; server-side skipped frames {st['dropped']} of {st['published']}")
    assert all(r >= 30 for r, _ in rates), rates
    assert all(d >= 10 for _, d in rates), rates
    # a send blocked on the closed tab would hold publish for write_timeout (2 s); what remains
    # is scheduling on a shared 2-core machine with Chromium busy closing the tab
    assert gone_ok and after and max(after) < 0.25
    pages[0].close()
