"""MIDI learn from the command line: bind a controller's controls to DanceDJ actions.

    python -m kagura.nodes.live.learn socket:127.0.0.1:9080 -o my_controller.yaml
    python -m kagura.nodes.live.learn port:"DDJ-400" -o ddj400.yaml --timeout 15

For each action of the two-deck layout (the entries of graphs/controllers/ddj.yaml, one per
control kind and deck) it prints what to move, binds the first control that moves and
writes a mapping file (checked by reading it back). Pads are not learned: add load entries
by hand.
"""
from __future__ import annotations

import argparse
import sys

from kagura.runner.errors import InputError
from .controller import learn

#: what the learn session asks for, in order
LAYOUT = ([{"action": "crossfader"}, {"action": "weights"}]
          + [dict(d, deck=deck) for deck in ("A", "B") for d in (
              {"action": "speed", "range": [0.92, 1.08]}, {"action": "scrub"}, {"action": "toggle"},
              {"action": "cue", "target": "best"}, {"action": "sync", "toggle": True})])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m kagura.nodes.live.learn", description=__doc__.split("\n\n")[0])
    p.add_argument("source", help="socket:HOST:PORT or port:NAME")
    p.add_argument("-o", "--out", required=True, help="mapping YAML to write")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for each control (default 10)")
    args = p.parse_args(argv)
    try:
        entries = learn(args.source, LAYOUT, timeout_s=args.timeout, out=args.out)
    except InputError as e:
        print(f"learn: {e}", file=sys.stderr)
        return 2
    print(f"wrote {len(entries)} controls to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
