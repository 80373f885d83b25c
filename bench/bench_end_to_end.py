"""End to end: load and analyze a simulated 1-task recording (the issue's < 2 s target).

Run:  OMP_NUM_THREADS=1 taskset -c 0 .venv/bin/python bench/bench_end_to_end.py [--runs 3]

A 58 s paper-cylinder recording (``simulate("paper-cylinder", dir, seed=7, speed=0.13)``, two
640 x 480 depth images, simulated once into ``--work``) is loaded on a 100 Hz timeline and
analyzed (Pass 1-3, in memory; writing task.json, the CSVs and the report is not included).
Prints each run's load and analysis times and the passes' shares, then the best run.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import tempfile
import time

from grasptrace.io import load_recording
from grasptrace.pipeline import analyze
from grasptrace.simulate import simulate


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "grasptrace-e2e"))
    args = ap.parse_args(argv)
    bundle = pathlib.Path(args.work) / "paper-cylinder-7"
    if not (bundle / "truth.json").exists():
        simulate("paper-cylinder", bundle, seed=7, speed=0.13, overwrite=bundle.exists())
    best = None
    for i in range(args.runs):
        t0 = time.perf_counter()
        rec = load_recording(bundle, rate_hz=100)
        t1 = time.perf_counter()
        an = analyze(rec)
        t2 = time.perf_counter()
        shares = {k: round(v, 3) for k, v in an.timings.items()}
        print(f"run {i + 1}: frames {an.track.n}, load {t1 - t0:.2f} s, analyze {t2 - t1:.2f} s,"
              f" total {t2 - t0:.2f} s {shares}")  # fmt: skip
        if best is None or t2 - t0 < best:
            best = t2 - t0
    print(f"best total of {args.runs}: {best:.2f} s; load average {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
