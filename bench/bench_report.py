"""Benchmark of the HTML report (grasptrace.report): time to make it and the folder's size.

A 1-task is simulated (the paper's cylinder, ``paper-cylinder``, fixed seed) and analysed; then
the report is made three ways, each ``--repeat`` times (median shown):

- ``in memory``: ``write_report(out, analysis)``, as ``grasptrace analyze`` does (modules
  already imported, the recording not read again);
- ``folder alone``: ``write_report(out)`` in the same process (task.json, the CSVs and the
  recording are read again);
- ``cold command``: ``grasptrace report OUT`` as a new process (Python start-up and imports
  included).

Targets (issue 6): under 3 s for a 1-task; the report folder under 6 MB (plotly.min.js alone
is ~4.8 MB). The size counts everything in the output folder (task.json, CSVs, report.html,
report_files/).

Run: .venv/bin/python bench/bench_report.py [--repeat 3] [--seed 3]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from grasptrace.pipeline import analyze_to_folder
from grasptrace.report import ASSETS_DIR, write_report
from grasptrace.simulate import simulate

TIME_TARGET_S = 3.0
SIZE_TARGET_B = 6_000_000


def _cpu() -> float:
    """CPU time (user + system) of this process and its finished children, s."""
    me, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _median_time(fn, repeat: int) -> tuple[float, float]:
    """Median wall-clock and CPU (this process) time of fn(), s."""
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), _cpu()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(_cpu() - c0)
    return statistics.median(wall), statistics.median(cpu)


def _size(folder: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        rec = simulate("paper-cylinder", tmp / "rec", seed=args.seed)
        t0 = time.perf_counter()
        result = analyze_to_folder(rec, tmp / "out", quiet=True)
        t_analyze = time.perf_counter() - t0
        out = result.output
        n_sub = len(result.analysis.subtasks)
        t_mem = _median_time(lambda: write_report(out, result.analysis, quiet=True), args.repeat)
        t_folder = _median_time(lambda: write_report(out, quiet=True), args.repeat)
        exe = pathlib.Path(sys.executable).with_name("grasptrace")
        cmd = [str(exe), "report", "-q", str(out)]
        t_cold = _median_time(
            lambda: subprocess.run(cmd, check=True, capture_output=True), args.repeat
        )
        total = _size(out)
        assets = {p.name: p.stat().st_size for p in sorted((out / ASSETS_DIR).iterdir())}
        html = (out / "report.html").stat().st_size

    print(f"paper-cylinder seed {args.seed}: {n_sub} subtask(s); analysis {t_analyze:.2f} s")
    print(f"report time (median of {args.repeat}):")
    print(
        f"  (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; cpu = user +"
        " system time, the cold command's included)"
    )
    for label, (t, c) in (
        ("in memory", t_mem),
        ("folder alone", t_folder),
        ("cold command", t_cold),
    ):
        verdict = "ok" if t < TIME_TARGET_S else "OVER"
        print(
            f"  {label:<13} wall {t:6.2f} s  cpu {c:5.2f} s"
            f"  (target < {TIME_TARGET_S:.0f} s: {verdict})"
        )
    verdict = "ok" if total < SIZE_TARGET_B else "OVER"
    print(f"output folder: {total / 1e6:.2f} MB (target < {SIZE_TARGET_B / 1e6:.0f} MB: {verdict})")
    print(f"  report.html {html / 1e3:8.1f} kB")
    for name, size in assets.items():
        print(f"  {ASSETS_DIR}/{name:<16} {size / 1e3:8.1f} kB")


if __name__ == "__main__":
    main()
