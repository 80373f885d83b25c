"""Run every benchmark of bench/ in turn (``make bench``), each in its own process.

Run:  .venv/bin/python bench/run_all.py [--quick] [--only NAME[,NAME...]]

Each benchmark prints its own figures (the ones BENCHMARKS.md quotes); this script runs them
with one BLAS/OpenMP thread, reports each one's exit status and wall time, and exits non-zero
when any failed. ``--quick`` passes small sizes to the long ones (a smoke run, not figures to
quote). The accuracy benchmark simulates about 200 recordings: expect an hour or more.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent

#: name -> (full arguments, quick arguments)
BENCHES: dict[str, tuple[list[str], list[str]]] = {
    "foundation": ([], []),
    "segmentation": ([], []),
    "registration": ([], ["--trials", "5", "--repeats", "1"]),
    "search": ([], ["--repeats", "3"]),
    "taxonomy": ([], []),
    "render": ([], []),
    "report": ([], ["--repeat", "1"]),
    "batch": ([], ["-n", "4"]),
    "long": ([], ["--minutes", "5"]),
    "end_to_end": ([], ["--runs", "1"]),
    "accuracy": ([], ["--n", "4", "--leaf-n", "1", "--paper-n", "1", "--screw-n", "1"]),
    "repetition": ([], ["--seed", "2000000", "--n-screw", "2", "--n-other", "2"]),
    "robot": (["--leaf-n", "3"], ["--leaf-n", "1"]),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes: a smoke run")
    ap.add_argument("--only", default=None, help="comma-separated names: " + ", ".join(BENCHES))
    args = ap.parse_args(argv)
    names = list(BENCHES) if args.only is None else args.only.split(",")
    unknown = [n for n in names if n not in BENCHES]
    if unknown:
        print(f"run_all: unknown benchmark(s) {unknown}; expected some of {list(BENCHES)}",
              file=sys.stderr)  # fmt: skip
        return 2
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    failed = []
    for name in names:
        full, quick = BENCHES[name]
        cmd = [sys.executable, str(HERE / f"bench_{name}.py"), *(quick if args.quick else full)]
        print(f"== {name}: {' '.join(cmd[1:])}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(cmd, env=env)
        print(f"== {name}: exit {rc}, {time.perf_counter() - t0:.0f} s", flush=True)
        if rc != 0:
            failed.append(name)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
