"""The DanceDJ view on the real live graph, in real time, with headless Chromium watching.

Runs graphs/dance_live.yaml (the demo MIDI performance -> controller -> motion.live_mixer ->
view.dance) in real time, opens the performer page and the audience page in headless
Chromium, and measures frames received and drawn per second in each browser against the
loop's own rate (the baseline, same run), the view node's tick cost, and saves a screenshot
of each page.

    .venv/bin/python tests/benchmarks/bench_view.py [--seconds 12] [--png docs/img/live_view.png] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))   # tests.live.probe (free_port)
ARGS = ["--no-sandbox", "--use-angle=swiftshader"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=12.0, help="how long to watch (the performance lasts 37 s)")
    ap.add_argument("--shot-at", type=float, default=9.5, help="seconds into the show for the screenshot")
    ap.add_argument("--png", default=None, help="performer screenshot (the audience one gets _audience)")
    ap.add_argument("--gpu", action="store_true", help="SwiftShader GPU compositing instead of --disable-gpu")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    from kagura.runner.cache import Cache
    from tests.live.probe import free_port
    from kagura.runner.live import run_live
    from kagura.runner.spec import load_graph

    port = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="kagura_view_"))
    graph = load_graph(REPO / "graphs" / "dance_live.yaml", {"view_port": port}, out_dir=tmp / "out")
    cache = Cache(tmp / "cache")
    run_live(graph, cache, frames=1, realtime=False)  # the batch part, so the show starts at once
    result = {}
    def show():
        result["r"] = r = run_live(graph, cache, duration=a.seconds + 2.0)
        print(f"live: {r.frames} frames, {r.stop_reason}, error {r.error}", file=sys.stderr)

    th = threading.Thread(target=show)
    th.start()
    url = f"http://127.0.0.1:{port}/"
    out = {}
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                              args=ARGS + ([] if a.gpu else ["--disable-gpu"]))
        pages = {"performer": b.new_page(viewport={"width": 1280, "height": 720}),
                 "audience": b.new_page(viewport={"width": 1280, "height": 720})}
        t_start = time.time()
        for name, pg in pages.items():
            for _ in range(100):  # the server starts on the loop's first tick
                try:
                    pg.goto(url + ("?audience=1" if name == "audience" else ""))
                    break
                except Exception:  # noqa: BLE001 - connection refused until then
                    time.sleep(0.1)
        time.sleep(2.0)
        s0 = {n: pg.evaluate("({...window.kaguraView.stats, now: performance.now()})") for n, pg in pages.items()}
        time.sleep(max(0.0, a.shot_at - (time.time() - t_start)))
        if a.png:
            png = Path(a.png)
            pages["performer"].screenshot(path=str(png))
            pages["audience"].screenshot(path=str(png.with_name(png.stem + "_audience.png")))
        time.sleep(max(0.0, a.seconds - (time.time() - t_start)))
        s1 = {n: pg.evaluate("({...window.kaguraView.stats, now: performance.now()})") for n, pg in pages.items()}
        for n in pages:
            dt = (s1[n]["now"] - s0[n]["now"]) / 1000
            out[n] = {"received_fps": round((s1[n]["received"] - s0[n]["received"]) / dt, 1),
                      "drawn_fps": round((s1[n]["drawn"] - s0[n]["drawn"]) / dt, 1),
                      "skipped": s1[n]["gaps"] - s0[n]["gaps"], "draw_ms": round(s1[n].get("drawMs", 0), 2)}
        b.close()
    th.join()
    r = result["r"]
    loop_fps = r.frames / max(r.seconds, 1e-9)
    figures = {"loop_ticked_fps": loop_fps, "loop_dropped_frames": r.dropped_frames,
               "loop_late_frames": r.late_frames, "compositing_gpu": bool(a.gpu)}
    for n, st in out.items():
        figures.update({f"{n}_{k}": v for k, v in st.items()})
        figures[f"{n}_received_vs_loop_fps_ratio"] = st["received_fps"] / loop_fps
    for node in ("view", "mixer"):
        figures.update({f"{node}_tick_{k}": v for k, v in r.stats[node].items() if k != "ticks"})
    print(f"DanceDJ view: {a.seconds:g} s in real time, 2 headless Chromium pages "
          f"({'SwiftShader GPU' if a.gpu else 'software compositing, --disable-gpu'})")
    print(f"  loop ticked {loop_fps:.1f} fps, {r.dropped_frames} dropped")
    print(f"  {'page':<11}{'received fps':>14}{'vs loop':>9}{'drawn fps':>11}{'skipped':>9}{'draw ms':>9}")
    for n, st in out.items():
        print(f"  {n:<11}{st['received_fps']:>14.1f}{figures[n + '_received_vs_loop_fps_ratio']:>9.2f}"
              f"{st['drawn_fps']:>11.1f}{st['skipped']:>9}{st['draw_ms']:>9.2f}")
    for node in ("view", "mixer"):
        print(f"  {node} tick: median {r.stats[node]['median_ms']:.3f} ms, p99 {r.stats[node]['p99_ms']:.2f} ms")
    if a.json:
        Path(a.json).write_text(json.dumps(figures, indent=1))
        print(f"wrote {a.json}")
    return 0 if r.ok else 1


if __name__ == "__main__":
    sys.exit(main())
