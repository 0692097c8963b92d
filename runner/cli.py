"""The `kagura` command line."""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import textwrap
from pathlib import Path

EXIT_OK, EXIT_FAILED, EXIT_INVALID = 0, 1, 2

_DESCRIPTION = """\
kagura runs YAML graphs of typed nodes that make musical character animation: blendshape
rigs by Character Transfer, singing faces from a voice, dances mixed like a DJ set. Results
are cached by content and written as USD stages.

commands:
   run        Run a graph (cached: an unchanged graph does no work)
   validate   Check a graph without running it
   nodes      List the node types
   describe   Show one node type's ports, parameters and documentation
   graph      Draw a graph's DAG (DOT, SVG or PNG)
   cache      Inspect or clean the cache (info, gc, clear)
   farm       Run one graph over a matrix of parameter rows on dask.distributed
   live       Run a graph's live nodes at a fixed frame rate (MIDI in, views, recorders)
   inspect    Show what a USD file holds (prims, joints, blendshapes, time range, layers, audio)
   env        Print the environment a USD process needs to see kagura's schemas
   blender-import  Import a kagura shot into Blender (fps, frame range, song) and save a .blend
   blender-addon   Write the Blender add-on as a zip (Blender 4.2+)

See 'kagura COMMAND --help' for a command's options.
"""


def _parse_duration(text: str) -> float:
    m = re.fullmatch(r"(\d+(?:\.\d+)?)([smhdw]?)", text.strip())
    if not m:
        raise argparse.ArgumentTypeError(f"bad duration {text!r}: use e.g. 30d, 12h, 90m")
    return float(m.group(1)) * {"": 1, "s": 1, "m": 60, "h": 3600, "d": 86400, "w": 604800}[m.group(2)]


def _add_graph_args(p, out=True):
    p.add_argument("graph", help="graph file (YAML)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                   help="override a graph parameter (repeatable)")
    if out:
        p.add_argument("--out", default="out", help="output folder (default: out)")


def _add_write_outside(p):
    p.add_argument("--write-outside", action="append", default=[], metavar="DIR",
                   help="let output files be written under DIR, outside --out (repeatable; without it an "
                        "output path that resolves outside --out is refused)")


def build_parser() -> argparse.ArgumentParser:
    from kagura import __version__

    parser = argparse.ArgumentParser(prog="kagura", usage="kagura [--version] [--help] COMMAND [ARGS]",
                                     description=_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"kagura {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", help=argparse.SUPPRESS, prog="kagura")

    p = sub.add_parser("run", help="run a graph", description="Run a graph. Exit code 0 when every node "
                       "ran or was cached, 1 when a node failed, 2 when the graph is invalid.")
    _add_graph_args(p)
    p.add_argument("--cache", default=None, help="cache folder (default: $KAGURA_CACHE or the user cache dir)")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    p.add_argument("-j", "--jobs", type=int, default=os.cpu_count() or 1, help="parallel branches (default: CPU count)")
    p.add_argument("--force", action="append", default=[], metavar="NODE", help="rerun NODE even if cached (repeatable)")
    p.add_argument("--executor", choices=("local", "dask"), default="local")
    p.add_argument("--scheduler", default=None, help="dask scheduler address (default: a LocalCluster on 127.0.0.1)")
    _add_write_outside(p)
    p.add_argument("-q", "--quiet", action="store_true", help="print only the summary")

    p = sub.add_parser("live", help="tick a graph's live nodes at a fixed frame rate",
                       description="Run the graph's batch part (cached), tick its live nodes every frame "
                       "until --frames/--duration, a node's stop (a MIDI file played out) or Ctrl-C, then run "
                       "the nodes after them (e.g. validate a recorded stage). Exit code 0 on a clean stop "
                       "(Ctrl-C included), 1 when a node failed, 2 when the graph is invalid.")
    _add_graph_args(p)
    p.add_argument("--cache", default=None, help="cache folder of the batch part (default: $KAGURA_CACHE or the user cache dir)")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    p.add_argument("-j", "--jobs", type=int, default=os.cpu_count() or 1, help="parallel branches of the batch part")
    p.add_argument("--fps", type=float, default=60.0, help="frames per second (default: 60)")
    p.add_argument("--duration", type=_parse_duration, default=None, help="stop after this much frame time (e.g. 90s, 5m)")
    p.add_argument("--frames", type=int, default=None, help="stop after this many frames")
    p.add_argument("--fast", action="store_true",
                   help="do not pace frames by the clock (same frame times: renders a recorded performance quickly)")
    _add_write_outside(p)
    p.add_argument("-q", "--quiet", action="store_true", help="print only the summary")

    p = sub.add_parser("validate", help="check a graph without running it",
                       description="Check a graph as `kagura run` would before running anything: every problem "
                       "of the file (with file:line), then its output paths (inside --out, or under a "
                       "--write-outside folder, and never onto an input). Exit code 0 when valid, 2 when not.")
    _add_graph_args(p)
    _add_write_outside(p)

    sub.add_parser("nodes", help="list node types")

    p = sub.add_parser("describe", help="show a node type's ports and parameters")
    p.add_argument("type", help="node type name, e.g. mesh.deformation_transfer")

    p = sub.add_parser("graph", help="draw a graph's DAG")
    _add_graph_args(p, out=False)
    p.add_argument("-o", "--output", default=None, help="file to write: .dot, .svg or .png (default: print DOT)")

    p = sub.add_parser("cache", help="inspect or clean the cache",
                       description="info names the cache in use and what it holds (and adopts a cache made by an "
                       "older kagura, whose folder holds only kagura's entries); gc and clear remove only what kagura "
                       f"wrote, in a folder with its marker file (CACHEDIR.TAG), and refuse any other folder.")
    p.add_argument("action", choices=("info", "gc", "clear"))
    p.add_argument("--cache", default=None, help="cache folder")
    p.add_argument("--older-than", type=_parse_duration, default=_parse_duration("30d"),
                   help="with gc: remove entries older than this (default: 30d)")

    p = sub.add_parser("farm", help="run a graph over a matrix of parameter rows on dask")
    p.add_argument("graph")
    p.add_argument("--matrix", required=True,
                   help="YAML list or CSV file of parameter rows, or NAME=GLOB (one row per matching file)")
    p.add_argument("--out", default="out/farm", help="farm folder: OUT/<instance id>/ and OUT/manifest.json, .csv")
    p.add_argument("--cache", default=None,
                   help="cache folder, on a filesystem every worker shares (default: $KAGURA_CACHE or the user cache dir)")
    p.add_argument("--scheduler", default=None,
                   help="dask scheduler: tcp://HOST:8786 or a scheduler file (default: a LocalCluster on 127.0.0.1)")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes (default: CPU count)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                   help="override a graph parameter in every instance (a row's own value wins)")
    p.add_argument("--retries", type=int, default=None,
                   help="times a task is rescheduled after its worker died (default: 2 on a LocalCluster; "
                        "a given scheduler keeps its own allowed-failures unless this is set)")
    _add_write_outside(p)
    p.add_argument("-q", "--quiet", action="store_true", help="print only failures and the summary")

    p = sub.add_parser("inspect", help="show what a USD file holds",
                       description="Prims by type, skeleton joints, blendshape count, animation range and fps, "
                       "the layers composed, audio prims (and whether their file exists), kagura's schemas.")
    p.add_argument("file", help="USD file (.usda, .usdc, .usd)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")

    p = sub.add_parser("env", help="print the environment USD needs for kagura's schemas",
                       description="Shell lines (export NAME=VALUE) that let any USD process (usdview, a DCC, "
                       "python) see kagura's schemas: eval \"$(kagura env)\".")

    p = sub.add_parser("blender-import", help="import a kagura shot into Blender",
                       description="Run the kagura_shot add-on in Blender: Blender's USD import, then the scene's "
                       "fps and frame range from the stage and the song on the sequencer. Prints what it made.")
    p.add_argument("file", help="the shot (shot.usda) or any kagura stage")
    p.add_argument("--blender", default=None,
                   help="a Blender executable or a Python with bpy (default: $KAGURA_BLENDER_PYTHON, "
                        ".venv-blender, blender on the PATH)")
    p.add_argument("--save", default=None, metavar="FILE.blend", help="save the scene as this .blend")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("blender-addon", help="write the Blender add-on as a zip",
                       description="The kagura_shot add-on as a zip for Blender 4.2+ (Preferences > Add-ons > "
                       "Install from Disk); it adds File > Import > kagura shot.")
    p.add_argument("-o", "--output", default="kagura_shot.zip", help="zip to write (default: kagura_shot.zip)")
    return parser


def _print_errors(e, stream=sys.stderr):
    print(str(e), file=stream)


def _load_graph(args):
    """The graph of a run/live command line, or None after printing every problem."""
    from .api import load
    from .errors import GraphError
    from .spec import parse_overrides

    try:
        return load(args.graph, parse_overrides(args.sets), out=args.out)
    except GraphError as e:
        _print_errors(e)
        return None


def _print_failures(records, quiet: bool):
    for rec in records:
        print(f"FAILED {rec.node} ({rec.type}) at {rec.location}: {rec.error}", file=sys.stderr)
        if rec.traceback and not quiet:
            print(textwrap.indent(rec.traceback.rstrip(), "    "), file=sys.stderr)


def _cmd_run(args) -> int:
    from .api import run
    from .progress import Reporter

    reporter = Reporter(quiet=args.quiet)
    graph = _load_graph(args)
    if graph is None:
        return EXIT_INVALID
    cache = None if args.no_cache else (args.cache or "default")
    try:
        result = run(graph, out=args.out, cache=cache, jobs=args.jobs, force=args.force,
                     executor=args.executor, scheduler=args.scheduler, reporter=reporter,
                     write_outside=args.write_outside)
    except KeyError as e:
        print(f"kagura run: {e.args[0]}", file=sys.stderr)
        return EXIT_INVALID
    c = result.counts()
    print(f"{graph.name}: {c['ran']} ran, {c['cached']} cached, {c['failed']} failed, {c['skipped']} skipped "
          f"in {result.seconds:.2f}s; report in {Path(args.out) / 'run.json'}", file=sys.stderr)
    for name, ref in graph.outputs.items():
        if result.records[ref.node].status in ("ran", "cached"):
            print(f"  {name} = {_short(result[name])}", file=sys.stderr)
    _print_failures(result.failed(), args.quiet)
    n_live = sum(bool(r.live) for r in result.records.values())
    if n_live:
        print(f"  {n_live} node{'s' * (n_live != 1)} (live, or after live ones) skipped: "
              f"`kagura live {args.graph}` runs them", file=sys.stderr)
    return EXIT_OK if result.ok else EXIT_FAILED


def _cmd_live(args) -> int:
    from .api import open_cache, writable_out
    from .execute import check_paths
    from .live import live_parts, run_live, write_live_report
    from .progress import Reporter

    reporter = Reporter(quiet=args.quiet)
    graph = _load_graph(args)
    if graph is None:
        return EXIT_INVALID
    try:
        live_nodes = live_parts(graph)[0]
    except ValueError as e:
        print(f"kagura live: {e}", file=sys.stderr)
        return EXIT_INVALID
    if not live_nodes:
        print(f"kagura live: {args.graph}: graph {graph.name!r} has no live node; run it with `kagura run`",
              file=sys.stderr)
        return EXIT_INVALID
    for flag, value in (("--fps", args.fps), ("--frames", args.frames), ("--duration", args.duration)):
        if value is not None and not (value > 0 and math.isfinite(value)):
            print(f"kagura live: {flag} must be positive and finite, got {value}", file=sys.stderr)
            return EXIT_INVALID
    check_paths(graph, graph.out_dir, args.write_outside)
    writable_out(args.out)
    cache = open_cache(None if args.no_cache else (args.cache or "default"), reporter)
    result = run_live(graph, cache, fps=args.fps, duration=args.duration, frames=args.frames,
                      realtime=not args.fast, jobs=args.jobs, reporter=reporter)
    report = write_live_report(result, Path(args.out))
    worst = max((s.get("p99_ms", 0.0) for s in result.stats.values()), default=0.0)
    print(f"\n{graph.name}: {result.frames} frames in {result.seconds:.2f}s at {result.fps:g} fps "
          f"({result.stop_reason}); {result.dropped_frames} dropped, slowest node p99 {worst:.2f} ms; "
          f"report in {report}", file=sys.stderr)
    for name, ref in graph.outputs.items():
        try:
            print(f"  {name} = {_short(result[name])}", file=sys.stderr)
        except KeyError:
            pass
    _print_failures(result.batch.failed() + [r for r in result.after.values() if r.status == "failed"], args.quiet)
    if result.error:
        print(f"FAILED {result.error}", file=sys.stderr)
        if result.traceback and not args.quiet:
            print(textwrap.indent(result.traceback.rstrip(), "    "), file=sys.stderr)
    return EXIT_OK if result.ok else EXIT_FAILED


def _short(value) -> str:
    from .types import File, Table

    if isinstance(value, File):
        return value.path
    if isinstance(value, (int, float, str, bool)):
        return repr(value)
    if isinstance(value, Table) and len(value.rows) <= 12:
        # small tables (a validation report, an evaluation) say more than their type name
        return "\n" + textwrap.indent(value.to_text(), "    ")
    return f"<{type(value).__name__}>"


def _cmd_validate(args) -> int:
    from .execute import check_paths

    g = _load_graph(args)
    if g is None:
        return EXIT_INVALID
    check_paths(g, g.out_dir, args.write_outside)      # an InputError: main prints it, exit 2
    print(f"{args.graph}: valid ({len(g.nodes)} nodes)")
    return EXIT_OK


def _cmd_nodes(args) -> int:
    from .nodes import all_node_types, load_problems

    types = all_node_types()
    width = max((len(t.name) for t in types), default=10)
    for t in types:
        print(f"{t.name:<{width}}  {t.summary}")
    for p in load_problems():
        print(f"warning: could not load {p}", file=sys.stderr)
    return EXIT_OK


def _cmd_describe(args) -> int:
    from .nodes import closest_names, get_node_type

    t = get_node_type(args.type)
    if t is None:
        near = closest_names(args.type)
        hint = f"; did you mean {' or '.join(near)}?" if near else "; `kagura nodes` lists them"
        print(f"kagura describe: unknown node type {args.type!r}{hint}", file=sys.stderr)
        return EXIT_INVALID
    print(f"{t.name}  (version {t.version}{', live' if t.live else ''})\n")
    print(textwrap.indent(t.doc or "(no documentation)", "  "))
    print("\ninputs:")
    for p in t.inputs.values():
        print(f"  {p.name}: {p.type_name}{' (optional)' if p.optional else ''}")
    print("outputs:")
    for p in t.outputs.values():
        print(f"  {p.name}: {p.type_name}")
    print("params:")
    for p in t.params.values():
        default = "required" if p.required else f"default {p.default!r}"
        bounds = ", ".join(f"{k} {v}" for k, v in (("≥", p.meta.ge), (">", p.meta.gt), ("≤", p.meta.le), ("<", p.meta.lt)) if v is not None)
        kind = {"input_file": ", input file", "output_file": ", output file"}.get(p.kind, "")
        print(f"  {p.name}: {p.type_text()} ({default}{', ' + bounds if bounds else ''}{kind})")
        if p.meta.doc:
            print(textwrap.indent(textwrap.fill(p.meta.doc, 80), "      "))
    return EXIT_OK


def _cmd_graph(args) -> int:
    from .draw import draw_graph
    from .errors import GraphError
    from .spec import load_graph, parse_overrides

    try:
        g = load_graph(args.graph, parse_overrides(args.sets))
    except GraphError as e:
        _print_errors(e)
        return EXIT_INVALID
    text = draw_graph(g, args.output)
    if args.output is None:
        print(text)
    else:
        print(f"wrote {args.output}")
    return EXIT_OK


def _cmd_cache(args) -> int:
    from .cache import Cache, default_cache_dir

    # only info adopts a cache made before the marker; gc and clear delete, so they never guess
    cache = Cache(args.cache or default_cache_dir(), adopt=args.action == "info")
    if args.action == "info":
        entries = cache.entries()
        total = sum(e.size for e in entries)
        source = "--cache" if args.cache else "$KAGURA_CACHE" if os.environ.get("KAGURA_CACHE") else "the user cache dir"
        ro = " (read-only: hits are used, nothing is stored)" if cache.read_only else ""
        print(f"cache: {cache.root} (from {source}){ro}\nentries: {len(entries)}\nsize: {total / 2**20:.1f} MiB")
        by_type: dict = {}
        for e in entries:
            n, s = by_type.get(e.node_type, (0, 0))
            by_type[e.node_type] = (n + 1, s + e.size)
        for t, (n, s) in sorted(by_type.items(), key=lambda kv: -kv[1][1]):
            print(f"  {t:<36} {n:>6} entries {s / 2**20:>10.1f} MiB")
    elif args.action == "gc":
        n, freed = cache.gc(args.older_than)
        print(f"removed {n} entries ({freed / 2**20:.1f} MiB) from {cache.root}")
    else:
        n = cache.clear()
        print(f"removed {n} entries from {cache.root}")
    return EXIT_OK


def _cmd_farm(args) -> int:
    from .farm import farm_main

    return farm_main(args)


def _domain_function(module: str, name: str):
    """A domain's function, imported by name: the engine imports no domain statically."""
    import importlib

    return getattr(importlib.import_module(module), name)


def _cmd_inspect(args) -> int:
    info = _domain_function("kagura.nodes.usd.inspect", "inspect_stage")(args.file)
    if args.json:
        print(json.dumps(info, indent=1, default=str))
    else:
        print(_domain_function("kagura.nodes.usd.inspect", "format_inspection")(info))
    return EXIT_OK


def _cmd_env(args) -> int:
    import shlex

    from kagura.usd_schemas import plugin_path

    print(f"export PXR_PLUGINPATH_NAME={shlex.quote(os.pathsep.join(filter(None, [plugin_path(), os.environ.get('PXR_PLUGINPATH_NAME', '')])))}")
    return EXIT_OK


def _cmd_blender_import(args) -> int:
    try:
        info = _domain_function("kagura.nodes.shot.blender", "blender_import")(args.file, blender=args.blender,
                                                                                 save=args.save)
    except RuntimeError as e:
        print(f"kagura blender-import: {e}", file=sys.stderr)
        return EXIT_FAILED
    if args.json:
        print(json.dumps(info, indent=1))
        return EXIT_OK
    sc = info["scene"]
    print(f"imported {args.file}: {len(info['objects'])} objects ({', '.join(info['objects'])})")
    print(f"  scene {sc['fps']:g} fps, frames {sc['frame_start']}-{sc['frame_end']}")
    for snd in sc["sounds"]:
        print(f"  sound strip {snd['name']}: {snd['file']} from frame {snd['frame_start']:g}")
    if args.save:
        print(f"  saved {args.save}")
    return EXIT_OK


def _cmd_blender_addon(args) -> int:
    path = _domain_function("kagura.nodes.shot.blender", "build_addon_zip")(args.output)
    print(f"wrote {path} (Blender 4.2+: Preferences > Add-ons > Install from Disk)")
    return EXIT_OK


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_INVALID
    handler = {"run": _cmd_run, "validate": _cmd_validate, "nodes": _cmd_nodes, "describe": _cmd_describe,
               "graph": _cmd_graph, "cache": _cmd_cache, "farm": _cmd_farm,
               "live": _cmd_live, "inspect": _cmd_inspect, "env": _cmd_env,
               "blender-import": _cmd_blender_import, "blender-addon": _cmd_blender_addon}[args.command]
    from .errors import KaguraError

    try:
        code = handler(args)
        sys.stdout.flush()
        return code
    except KeyboardInterrupt:
        print("kagura: interrupted", file=sys.stderr)
        return 130
    except KaguraError as e:
        # a user's mistake found outside any node (a path, a cache folder): its message alone
        print(f"kagura {args.command}: {e}", file=sys.stderr)
        return EXIT_INVALID
    except BrokenPipeError:
        # the reader left (`kagura nodes | head -1`): what it read is what it wanted; point
        # stdout at /dev/null so the interpreter's last flush does not complain either
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":
    raise SystemExit(main())
