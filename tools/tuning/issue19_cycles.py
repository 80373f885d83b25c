"""Issue 19 (session 5) tuning scratch: cycle counts on bench_segmentation's synthetic generator.

Run: PYTHONPATH=src:bench:tests .venv/bin/python tools/tuning/issue19_cycles.py [--mc N] [--long]

Prints, per true repetition of the 615 s recording (seed 2024) and/or the Monte-Carlo (seed 7),
the found interval's start/end error and cycle count against the truth (f x duration); a
development set for the cycle definition (not an evaluation set).
"""

from __future__ import annotations

import argparse

import numpy as np
from test_segmentation import make_task, monte_carlo_task

from grasptrace.profiles import compute_profiles
from grasptrace.repetition import RepetitionConfig, detect_repetition
from grasptrace.segmentation import segment


def rows_of(task, cfg, label):
    prof = compute_profiles(task["t"], task["tips_W"], task["origin_W"])
    seg = segment(prof)
    rep = detect_repetition(prof.t, prof.area, [s.manipulation for s in seg.subtasks], cfg)
    out = []
    used = set()
    for s0, s1, f in task["repetitive"]:
        hits = [i for i, iv in enumerate(rep.intervals) if iv.start < s1 and iv.end > s0]
        used.update(hits)
        if not hits:
            out.append((label, s0, s1, f, None))
            continue
        iv = rep.intervals[hits[0]]
        out.append((label, s0, s1, f, iv))
    fps = [iv for i, iv in enumerate(rep.intervals) if i not in used]
    return out, fps


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mc", type=int, default=0)
    ap.add_argument("--long", action="store_true")
    ap.add_argument("--method", default="cycles")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()
    cfg = RepetitionConfig(method=args.method)
    allrows, allfp = [], []
    if args.long:
        r, fp = rows_of(make_task(np.random.default_rng(2024), n_subtasks=36, screw=True), cfg, "L")
        allrows += r
        allfp += [("L", x) for x in fp]
    rng = np.random.default_rng(7)
    for k in range(args.mc):
        tk = monte_carlo_task(rng)
        r, fp = rows_of(tk, cfg, f"M{k}")
        allrows += r
        allfp += [(f"M{k}", x) for x in fp]
    ds, de, dc = [], [], []
    for label, s0, s1, f, iv in allrows:
        if iv is None:
            if not args.quiet:
                print(f"{label} {s0:7.2f}-{s1:7.2f} {f:.2f} Hz x{f * (s1 - s0):.1f}: MISSED")
            continue
        ds.append(iv.start - s0)
        de.append(iv.end - s1)
        dc.append(iv.cycles - f * (s1 - s0))
        if not args.quiet:
            print(
                f"{label} {s0:7.2f}-{s1:7.2f} {f:.2f} Hz x{f * (s1 - s0):.1f}: found "
                f"{iv.start:7.2f}-{iv.end:7.2f} {iv.frequency_hz:.2f} Hz x{iv.cycles:.1f} "
                f"dstart {iv.start - s0:+.2f} s ({(iv.start - s0) * f:+.2f} cyc) dcyc "
                f"{iv.cycles - f * (s1 - s0):+.1f}"
            )
    for label, iv in allfp:
        print(f"{label} FP {iv.start:.2f}-{iv.end:.2f} {iv.frequency_hz:.2f} Hz x{iv.cycles}")
    ds, de, dc = np.array(ds), np.array(de), np.array(dc)
    n_true = len(allrows)
    print(
        f"true {n_true}, found {ds.size}, FP {len(allfp)}; cycles within +-1 "
        f"{np.mean(np.abs(dc) <= 1):.0%}; start error median {np.median(ds):+.2f} s "
        f"(|.| p90 {np.percentile(np.abs(ds), 90):.2f}); end error median {np.median(de):+.2f} s"
    )


if __name__ == "__main__":
    main()
