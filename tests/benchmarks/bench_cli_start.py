"""What a ``kagura`` command costs before it does anything: ``kagura run`` of a malformed graph
(refused at load) and of graphs/hello.yaml, each N times in a fresh process, as it is now and
with networkx imported first (what every command paid until runner.spec stopped importing it;
the baseline, measured in the same run, runs alternating with it). CPU is the children's user +
system time, which a loaded machine distorts less than the wall time.

    .venv/bin/python tests/benchmarks/bench_cli_start.py [--runs 10] [--json out/bench/cli_start.json]
"""
from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchfig import end_figures, machine_text, print_rows, start_figures, write_json  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
_MAIN = "import sys; from kagura.runner.cli import main; sys.exit(main(sys.argv[1:]))"


def _one(prefix: str, args: list[str], cwd: Path) -> tuple[float, float]:
    r0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    subprocess.run([sys.executable, "-c", prefix + _MAIN, *args], capture_output=True, cwd=cwd)
    t1, r1 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
    return (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime), t1 - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10, help="runs of each command and variant")
    ap.add_argument("--json", type=Path, help="write the figures as one flat JSON object")
    a = ap.parse_args(argv)
    f = start_figures()
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        (d / "bad.yaml").write_text("kagura: 1\nnodes:\n  a: {type: core.number, inputs: 5}\n")
        cases = [["run", str(d / "bad.yaml"), "--no-cache", "--out", str(d / "o1")],
                 ["run", str(REPO / "graphs" / "hello.yaml"), "--no-cache", "--out", str(d / "o2")]]
        got = {"now": [0.0, 0.0], "networkx_first": [0.0, 0.0]}
        for _ in range(a.runs):
            for variant, prefix in (("networkx_first", "import networkx; "), ("now", "")):
                for args in cases:
                    cpu, wall = _one(prefix, args, d)
                    got[variant][0] += cpu
                    got[variant][1] += wall
    n = a.runs * len(cases)
    for variant, (cpu, wall) in got.items():
        f[f"cli_start_{variant}_cpu_ms"] = cpu / n * 1000
        f[f"cli_start_{variant}_wall_ms"] = wall / n * 1000
    f["cli_start_cpu_ratio_vs_networkx_first"] = got["now"][0] / got["networkx_first"][0]
    f["runs"] = n
    end_figures(f)
    print(f"kagura command start-up, {n} runs per variant ({machine_text(f)})")
    print_rows(f, [("CPU per command now (ms)", "cli_start_now_cpu_ms", ".0f"),
                   ("CPU per command, networkx imported first (ms)", "cli_start_networkx_first_cpu_ms", ".0f"),
                   ("wall per command now (ms)", "cli_start_now_wall_ms", ".0f"),
                   ("wall per command, networkx imported first (ms)", "cli_start_networkx_first_wall_ms", ".0f"),
                   ("CPU now / networkx first", "cli_start_cpu_ratio_vs_networkx_first", ".2f")])
    write_json(f, a.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
