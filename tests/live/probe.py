"""Live test support (tests and benchmarks): a probe node, a free port, dance_live with a probe, messages."""
from __future__ import annotations

import socket
import time
from pathlib import Path

from kagura.runner import node

#: (time.perf_counter(), [action dicts]) per frame that applied actions
PROBE: list = []
#: (t, loop_time(), time.perf_counter()) per frame, at the end of the chain
FRAMES: list = []


@node("testlive.probe", version=1, output="seen")
class Probe:
    """Test only: the wall-clock time each frame's applied actions reached the end of the chain."""

    def __init__(self):
        PROBE.clear()
        FRAMES.clear()

    def tick(self, t: float, events: list, frame: dict) -> int:
        from kagura.runner import loop_time

        now = time.perf_counter()
        FRAMES.append((t, loop_time(), now))
        if frame["actions"]:
            PROBE.append((now, [dict(a) for a in frame["actions"]]))
        return len(PROBE)


def cc(control, value, channel=0):
    """A control change, as a controller sends it."""
    import mido

    return mido.Message("control_change", control=control, value=value, channel=channel)


def press(note, channel=0, velocity=127):
    """A button press (note on)."""
    import mido

    return mido.Message("note_on", note=note, channel=channel, velocity=velocity)


#: the live DanceDJ graph
DANCE_LIVE = Path(__file__).resolve().parents[2] / "graphs" / "dance_live.yaml"


def free_port() -> int:
    """A TCP port on 127.0.0.1 nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def dance_live_with(probe: str, path) -> Path:
    """Write graphs/dance_live.yaml with one more live node (`probe`, a YAML mapping line such
    as ``{type: testlive.probe, inputs: {frame: mixer.frame}}``) as node ``probe`` to `path`."""
    text = DANCE_LIVE.read_text().replace("${graph_dir}", str(DANCE_LIVE.parent))
    marker = "  # ---- after the loop"
    assert marker in text, f"{DANCE_LIVE} lost its '{marker.strip()}' line"
    path = Path(path)
    path.write_text(text.replace(marker, f"  probe:   {probe}\n{marker}"))
    return path
