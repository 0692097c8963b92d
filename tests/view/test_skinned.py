"""The 3D stage's skinned character (stage3d.js, issue 16) in a real headless Chromium on
SwiftShader's WebGL2: Khronos' Cesium Man (../shared/data/character/CesiumMan.glb) drawn in the
three views instead of the mannequin, posed by bone directions from the dancer's frames.

    .venv/bin/python tests/view/test_skinned.py --png docs/img/stage3d_skinned.png

writes the docs' screenshot.
"""
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
if __name__ == "__main__":
    sys.path.insert(0, str(REPO))
from tests.view.frames import DemoSet  # noqa: E402
from tests.view.test_stage3d import (GL_ARGS, VIEWS, _launch, browser, open_page, pixels,  # noqa: E402,F401
                                     wait_rendered)

CESIUM = Path("/work/shared/data/character/CesiumMan.glb")
pytestmark = pytest.mark.skipif(not CESIUM.exists(), reason="needs ../shared/data/character/CesiumMan.glb")


@pytest.fixture(scope="module")
def frames():
    ds = DemoSet()  # A plays, B is cued and plays, the crossfader moves from frame 60
    return [ds.frame() for _ in range(150)]


def wait_character(page, seq):
    """Until every view has its character loaded and has drawn frame `seq` or later with it."""
    page.wait_for_function("window.kaguraStage3d.character.status === 'ready' || "
                           "window.kaguraStage3d.character.status === 'mannequin'", timeout=60000)
    assert page.evaluate("window.kaguraStage3d.character.status") == "ready", \
        page.evaluate("window.kaguraStage3d.character.note")
    wait_rendered(page, seq)


def bone_errors(page, key, frame) -> dict:
    """Angle (degrees) between each bone the character drives in view `key` and the dancer's
    bone in `frame` (the deck's or the mix's positions), by the two skeletons' profiles."""
    from kagura.nodes.motion.retarget import BONES, detect_profile

    got = page.evaluate("k => window.kaguraStage3d.characterJoints(k)", key)
    prof = detect_profile(frame["joints"])["joints"]
    pos = np.asarray(frame["mix"] if key == "mix" else frame["decks"][key]["positions"])
    # positions travel as integer millimetres
    pos = np.rint(pos * 1000) / 1000
    P = {r: pos[frame["joints"].index(n)] for r, n in prof.items()}
    out = {}
    for a, b in BONES:
        if a not in got["mapped"]:
            continue
        u, v = P[b] - P[a], np.subtract(got["joints"][b], got["joints"][a])
        out[a] = float(np.degrees(np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1))))
    return out


def test_the_skinned_character_is_drawn_and_follows_the_dancers_bones(browser, frames):
    from kagura.nodes.view.server import ViewServer

    with ViewServer(port=0) as view:
        view.set_character(CESIUM)
        page, errors = open_page(browser, view.url)
        assert page.evaluate("window.kaguraStage3d.active"), page.evaluate("window.kaguraStage3d.reason")
        wait_character(page, view.publish(frames[30]))
        wait_rendered(page, view.publish(frames[31]))
        scene = page.evaluate("""(keys) => keys.map(k => { const v = window.kaguraStage3d.views[k]; let skinned = 0;
            v.scene.traverse(o => { if (o.isSkinnedMesh && o.visible) skinned++; });
            return [skinned, v.char.group.visible, v.man.group.visible, v.note.style.display]; })""", list(VIEWS))
        assert scene == [[1, True, False, "none"]] * 3, scene  # the skinned mesh instead of the mannequin
        before = {k: pixels(page, k) for k in VIEWS}
        bones0 = {k: np.array(page.evaluate("k => window.kaguraStage3d.characterJoints(k).bones", k)) for k in VIEWS}
        err0 = {k: bone_errors(page, k, frames[31]) for k in VIEWS}

        start = time.perf_counter()
        for k, f in enumerate(frames[32:62]):  # half a second of the show at 60 Hz
            seq = view.publish(f)
            time.sleep(max(0.0, start + (k + 1) / 60 - time.perf_counter()))
        wait_rendered(page, seq)
        after = {k: pixels(page, k) for k in VIEWS}
        bones1 = {k: np.array(page.evaluate("k => window.kaguraStage3d.characterJoints(k).bones", k)) for k in VIEWS}
        err1 = {k: bone_errors(page, k, frames[61]) for k in VIEWS}
        for k in VIEWS:
            changed = np.abs(after[k] - before[k]).max(axis=-1) > 24
            turned = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(bones0[k] * bones1[k], axis=-1)), 0, 1)))
            print(f"\n{k}: {changed.mean():.3f} of the view changed; bones turned up to {turned.max():.0f} deg; "
                  f"bone direction error mean {np.mean(list(err0[k].values())):.2f} / {np.mean(list(err1[k].values())):.2f} deg, "
                  f"max {max(err0[k].values()):.2f} / {max(err1[k].values()):.2f} over {len(err1[k])} bones")
            assert changed.mean() > 0.005, (k, changed.mean())
            assert turned.max() > 5, k  # its bones move between frames
            for err in (err0[k], err1[k]):
                # every role bone but the shoulders: Cesium Man has no clavicles (its chest drives)
                assert len(err) == 13 and "l_shoulder" not in err and "r_shoulder" not in err, sorted(err)
                assert np.mean(list(err.values())) < 15, (k, err)
        assert not errors
        page.close()


CMU = Path("/work/shared/data/bvh/cmu_005_02.bvh")


@pytest.mark.skipif(not CMU.exists(), reason="needs the shared CMU BVH (../shared/data/bvh)")
def test_a_captured_100_joint_dancer_poses_the_character_too(browser, frames):
    """The CMU capture's CC_Base skeleton (its profile, twist and finger joints between the role
    joints) drives Cesium Man as the demo skeleton does."""
    from kagura.nodes.motion.bvh import read_bvh
    from kagura.nodes.motion.skeleton import pose_positions
    from kagura.nodes.view.server import ViewServer

    d = read_bvh(CMU)
    with ViewServer(port=0) as view:
        view.set_character(CESIUM)
        page, errors = open_page(browser, view.url)
        for i, t in enumerate((0, 60)):
            pos = (pose_positions(d["parents"], d["offsets"], d["root_translation"][t], d["rotations"][t])
                   + d["offsets"][0]) * 0.01
            f = dict(frames[10], joints=list(d["joint_names"]), parents=[int(p) for p in d["parents"]], mix=pos,
                     decks={"A": dict(frames[10]["decks"]["A"], positions=pos), "B": None})
            seq = view.publish(f)
            if i == 0:
                wait_character(page, seq)
            wait_rendered(page, seq, ["A", "mix"])
            err = bone_errors(page, "mix", f)
            print(f"\nCMU frame {t}: bone direction error mean {np.mean(list(err.values())):.2f}, "
                  f"max {max(err.values()):.2f} deg over {len(err)} bones")
            assert len(err) == 13 and np.mean(list(err.values())) < 15, err
        assert not errors
        page.close()


def test_without_a_profile_for_the_dancer_the_mannequin_stays_and_the_page_says_so(browser, frames):
    from kagura.nodes.view.server import ViewServer

    f = dict(frames[20], joints=[f"j{i}" for i in range(len(frames[20]["joints"]))])
    with ViewServer(port=0) as view:
        view.set_character(CESIUM)
        page, errors = open_page(browser, view.url)
        wait_rendered(page, view.publish(f))
        assert page.evaluate("window.kaguraStage3d.character.status") == "mannequin"
        note = page.locator("#col-mix .label", has_text="no skeleton profile fits the dancer's joints")
        assert note.is_visible()
        shown = page.evaluate("(keys) => keys.map(k => [window.kaguraStage3d.views[k].char, "
                              "window.kaguraStage3d.views[k].man.group.visible])", list(VIEWS))
        assert shown == [[None, True]] * 3
        assert not errors
        page.close()


def test_the_server_serves_that_file_only_and_refuses_a_file_that_is_no_glb(tmp_path):
    from kagura.nodes.view.server import ViewServer
    from kagura.runner.errors import InputError

    with ViewServer(port=0) as view:
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(view.url + "character.glb")
        view.set_character(CESIUM)
        with urllib.request.urlopen(view.url + "character.glb") as r:
            assert r.headers["Content-Type"] == "model/gltf-binary" and r.read() == CESIUM.read_bytes()
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(view.url + "character.glb/../state.json.glb")
        bad = tmp_path / "c.glb"
        bad.write_bytes(b"not a glb at all, really")
        with pytest.raises(InputError, match=f"{bad}: not a binary glTF"):
            view.set_character(bad)


def test_view_dance_serves_the_character_its_graph_names(frames):
    import json

    from kagura.nodes.view.nodes import DanceView

    node = DanceView(port=0, character=str(CESIUM))
    try:
        node.tick(0.0, [], frames[0])
        with urllib.request.urlopen(node.server.url + "state.json") as r:
            skel = json.loads(r.read())["skeleton"]
        assert skel["profile"]["name"] == "kagura_demo" and skel["character"]["profile"]["name"] == "cesium_man"
        assert skel["character"]["url"] == "/character.glb"
        with urllib.request.urlopen(node.server.url + "character.glb") as r:
            assert r.read()[:4] == b"glTF"
    finally:
        node.close()


def main(argv=None) -> int:
    """The docs' screenshot of the 3D stage with Cesium Man (--png, mid-crossfade) and the drawing
    rate of the skinned character against the mannequin in the same browser and run."""
    import json
    import os

    from playwright.sync_api import sync_playwright

    from kagura.nodes.view.server import ViewServer
    from tests.view.test_stage3d import _publish, bench_args

    a = bench_args(main.__doc__, argv)
    out = {}
    with ViewServer(port=0) as view, sync_playwright() as p:
        b = _launch(p, GL_ARGS + (["--disable-gpu"] if a.disable_gpu else []))
        # the mannequin first (the baseline), then the skinned character, each on a fresh demo set
        for name, character in (("mannequin", None), ("skinned", CESIUM)):
            view.set_character(character)
            page = b.new_page(viewport={"width": 1280, "height": 720})
            page.goto(view.url)
            page.wait_for_function("window.kaguraStage3d && window.kaguraStage3d.active", timeout=30000)
            ds = DemoSet()
            if character is not None:
                wait_character(page, view.publish(ds.frame()))
            if a.png and character is not None:
                wait_rendered(page, _publish(view, ds, 130 / 60))  # mid-crossfade, both decks dancing
                time.sleep(1.2)  # the status line's once-a-second update
                page.screenshot(path=a.png)
                print(f"wrote {a.png}")
            _publish(view, ds, 1.0)  # warm up: the contexts, the shaders
            drawn = "[window.kaguraStage3d.views.mix.renders, performance.now()]"
            n0 = page.evaluate(drawn)
            _publish(view, ds, a.seconds)
            n1 = page.evaluate(drawn)
            out[f"stage3d_{name}_drawn_fps"] = round((n1[0] - n0[0]) / ((n1[1] - n0[1]) / 1000), 2)
            out[f"stage3d_{name}_render_ms_ema_all_views"] = round(page.evaluate("window.kaguraStage3d.stats.renderMs"), 2)
            page.close()
        b.close()
    out["stage3d_skinned_over_mannequin_drawn_ratio"] = round(
        out["stage3d_skinned_drawn_fps"] / max(out["stage3d_mannequin_drawn_fps"], 1e-9), 3)
    out["load_average_1min"] = round(os.getloadavg()[0], 2)
    out["software_compositing"] = bool(a.disable_gpu)
    print(f"{'character':<12}{'drawn fps':>10}{'render ms (3 views, EMA)':>26}")
    for name in ("mannequin", "skinned"):
        print(f"{name:<12}{out[f'stage3d_{name}_drawn_fps']:>10.1f}{out[f'stage3d_{name}_render_ms_ema_all_views']:>26.1f}")
    print(f"skinned / mannequin drawn: {out['stage3d_skinned_over_mannequin_drawn_ratio']:.2f}; load {out['load_average_1min']}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
