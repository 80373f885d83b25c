"""Long recordings in bounded memory: a 2-hour, 120 Hz glove + tracker recording.

Writes a synthetic bundle of 864,000 glove and tracker frames (the hand reaches, stops, closes
the fingers, carries, stops, opens and departs, again and again: many subtasks), then runs
``python -m grasptrace analyze`` on it in a subprocess and reports its wall time and peak
resident memory (``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss``, measured, not estimated),
plus the time to read the two CSV files alone.

Usage::

    python bench/bench_long.py [--minutes 120] [--rate 120] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from grasptrace.csvio import read_numeric_csv
from grasptrace.hand import GLOVE18_COLUMNS

TOML = """format = "grasptrace-recording/1"
hand = "right"
description = "bench_long: repeated pick-and-place, synthetic"

[glove]
file = "glove.csv"
sensors = 18
units = "deg"

[tracker]
file = "tracker.csv"
position_units = "cm"
orientation = "azimuth-elevation-roll"
"""

CYCLE_S = 20.0  # one subtask: reach 4 s, close 1 s, carry 6 s, open 1 s, depart 4 s, rest 4 s


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def synthesize(n: int, rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (n,), glove degrees (n, 18), tracker rows (n, 6): x, y, z cm, azimuth, elev, roll)."""
    t = np.arange(n) / rate
    c = np.mod(t, CYCLE_S)
    # Flexion: open 5 deg, closed 55 deg; closes over [4, 5] s, opens over [11, 12] s.
    close = _smoothstep(c - 4.0) - _smoothstep(c - 11.0)
    rng = np.random.default_rng(0)
    glove = 5 + 50 * close[:, None] * np.ones((1, 18)) + rng.normal(0, 0.5, (n, 18))
    glove[:, [0, 1, 2, 3]] *= 0.6  # thumb joints flex less
    # Position (cm): reach from home to the object over [0, 4], stand still, carry 20 cm over
    # [5, 11], stand, go home over [12, 16], rest.
    reach = _smoothstep(c / 4.0)
    carry = _smoothstep((c - 5.0) / 6.0)
    depart = _smoothstep((c - 12.0) / 4.0)
    x = 30 * reach * (1 - depart) + 20 * carry * (1 - depart)
    y = 10 * np.sin(2 * np.pi * t / 600.0)
    z = 25 - 15 * reach * (1 - depart)
    tracker = np.column_stack([x, y, z, 5 * np.sin(c / 3), 0 * t, 0 * t])
    tracker[:, :3] += rng.normal(0, 0.05, (n, 3))
    return t, glove, tracker


def write_bundle(root: pathlib.Path, minutes: float, rate: float) -> int:
    n = int(round(minutes * 60 * rate))
    t, glove, tracker = synthesize(n, rate)
    root.mkdir(parents=True, exist_ok=True)
    (root / "recording.toml").write_text(TOML)
    np.savetxt(root / "glove.csv", np.column_stack([t, glove]), delimiter=",",
               fmt=["%.6f"] + ["%.3f"] * 18, header=",".join(("t", *GLOVE18_COLUMNS)),
               comments="")  # fmt: skip
    np.savetxt(root / "tracker.csv", np.column_stack([t, tracker]), delimiter=",",
               fmt=["%.6f"] + ["%.4f"] * 6, header="t,x,y,z,azimuth,elevation,roll",
               comments="")  # fmt: skip
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=120.0)
    ap.add_argument("--rate", type=float, default=120.0)
    ap.add_argument("--keep", metavar="DIR", help="write the bundle here and keep it")
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory(prefix="bench_long-")
    base = pathlib.Path(args.keep) if args.keep else pathlib.Path(tmp.name)
    rec, out = base / "rec", base / "out"
    t0 = time.perf_counter()
    if not (rec / "recording.toml").exists():
        n = write_bundle(rec, args.minutes, args.rate)
    else:
        n = int(round(args.minutes * 60 * args.rate))
    mb = {f: os.path.getsize(rec / f) / 1e6 for f in ("glove.csv", "tracker.csv")}
    print(f"bundle: {n} frames ({args.minutes:g} min at {args.rate:g} Hz), written in"
          f" {time.perf_counter() - t0:.1f} s; glove.csv {mb['glove.csv']:.0f} MB,"
          f" tracker.csv {mb['tracker.csv']:.0f} MB")  # fmt: skip

    t0 = time.perf_counter()
    read_numeric_csv(rec / "glove.csv", ("t", *GLOVE18_COLUMNS), label="glove.csv")
    t_glove = time.perf_counter() - t0
    t0 = time.perf_counter()
    read_numeric_csv(rec / "tracker.csv", ("t", "x", "y", "z", "azimuth", "elevation", "roll"),
                     label="tracker.csv")  # fmt: skip
    t_tracker = time.perf_counter() - t0
    print(f"csv read: glove {t_glove:.2f} s, tracker {t_tracker:.2f} s")

    argv = [sys.executable, "-m", "grasptrace", "analyze", str(rec), "-o", str(out), "-q",
            "--force"]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}  # one core  # fmt: skip
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    peak_mb = after.ru_maxrss / 1024  # KiB on Linux
    if proc.returncode != 0:
        print(proc.stdout, proc.stderr, sep="\n")
        print(f"analyze failed with exit code {proc.returncode}")
        return 1
    doc = json.loads((out / "task.json").read_text())
    print(f"analyze: {wall:.1f} s wall, {cpu:.1f} s CPU, peak RSS {peak_mb:.0f} MB;"
          f" {len(doc['subtasks'])} subtasks, {len(doc['warnings'])} warnings")  # fmt: skip
    print("timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in doc["timings_s"].items()))
    ok = peak_mb < 2048 and wall < 60
    print(f"targets (peak < 2048 MB, wall < 60 s): {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
