"""What every live benchmark prints and writes around its own figures: the machine's load at
the start and the end, a table of rows, the flat ``--json`` object.

    f = start_figures()
    ...                          # f.update(the run's figures)
    end_figures(f)
    print(f"... ({machine_text(f)}) ...")
    print_rows(f, [(label, key, format), ...])
    write_json(f, args.json)
"""
from __future__ import annotations

import json
import os
from pathlib import Path

__all__ = ["start_figures", "end_figures", "machine_text", "print_rows", "write_json"]


def start_figures() -> dict:
    """``{"loadavg_1min_at_start", "cpus"}``: a run's figures start with the machine's load."""
    return {"loadavg_1min_at_start": os.getloadavg()[0], "cpus": os.cpu_count()}


def end_figures(f: dict) -> dict:
    """Add ``loadavg_1min_at_end`` to `f` (returned)."""
    f["loadavg_1min_at_end"] = os.getloadavg()[0]
    return f


def machine_text(f: dict) -> str:
    """``"2 CPUs, load average 1.20 -> 1.50"``."""
    return (f"{f['cpus']} CPUs, load average {f['loadavg_1min_at_start']:.2f} -> "
            f"{f.get('loadavg_1min_at_end', float('nan')):.2f}")


def print_rows(f: dict, rows, width: int = 52) -> None:
    """A two-column table of ``(label, key, format)`` rows; a key missing from `f` is skipped."""
    print(f"  {'figure':<{width}}{'value':>12}")
    for label, key, fmt in rows:
        if key in f:
            print(f"  {label:<{width}}{format(f[key], fmt):>12}")


def write_json(f: dict, path) -> None:
    """Write `f` as one JSON object to `path` (nothing when `path` is None) and say so."""
    if path:
        Path(path).write_text(json.dumps(f, indent=1))
        print(f"\nwrote {path}")
