"""The face's own stream to the pages: ViewServer.publish_face, frame or no frame (docs/live_view.md)."""
from __future__ import annotations

import time

from kagura.nodes.view.face import face_message
from kagura.nodes.view.server import ViewServer

from .client import Page


def _face(i, w):
    return face_message({"index": i, "t": i / 60, "weights": {"eyeBlink_L": w, "browInnerUp": 1 - w},
                         "head": {"yaw": 2.0 * i}}, ["eyeBlink_L", "browInnerUp"])


def _connected(view, page):
    deadline = time.time() + 5
    while view.clients == 0 and time.time() < deadline:
        time.sleep(0.01)
    page.read_until(lambda ev: any(e == "hello" for e, _ in ev))


def test_faces_reach_a_page_without_frames_newest_only_never_older():
    with ViewServer(port=0) as view:
        page = Page(view.port)
        _connected(view, page)
        view.set_face(["eyeBlink_L", "browInnerUp"])
        assert view.publish_face(_face(1, 0.25))
        page.read_until(lambda ev: any(e == "face" for e, _ in ev))
        kinds = [e for e, _ in page.events]
        assert "frame" not in kinds and kinds.index("face_meta") < kinds.index("face")
        first = [d for e, d in page.events if e == "face"][0]
        assert first["i"] == 1 and first["w"] == [250, 750] and first["head"] == [2.0, 0.0, 0.0]
        # an older face is refused and never sent; the same face again sends nothing
        assert not view.publish_face(_face(0, 0.9))
        assert not view.publish_face(_face(1, 0.25))
        assert view.publish_face(_face(3, 0.5))
        page.read_until(lambda ev: any(e == "face" and d["i"] == 3 for e, d in ev))
        got = [d["i"] for e, d in page.events if e == "face"]
        assert got == [1, 3], got
        page.close()
