"""Tuning scratch for issue 15: simulate "natural" recordings once, cache their profiles, and
segment them (tuning seeds 2500000-2599999 only; evaluation seeds belong to
bench/bench_segmentation.py --natural: 4500000+ since the slide-off and the handovers on the
move were added, 2400000+ and 3100000+ before, now development seeds).

Run: PYTHONPATH=src .venv/bin/python tools/tuning/issue15_natural.py --seeds 2500000-2500019 [-v]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "bench"))
from bench_segmentation import natural_profiles, score_natural  # noqa: E402

from grasptrace.segmentation import segment_arrays  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="2500000-2500019")
    ap.add_argument("--work", required=True, type=pathlib.Path, help="simulated recordings")
    ap.add_argument("-v", action="store_true")
    a = ap.parse_args()
    lo, hi = (int(x) for x in a.seeds.split("-"))
    if not 2500000 <= lo <= hi < 2600000:
        raise SystemExit("tuning seeds are 2500000-2599999 (4500000+ are the evaluation's)")
    recs = natural_profiles(range(lo, hi + 1), pathlib.Path(a.work))
    rows = []
    for r in recs:
        if "skipped" in r:
            print(r["seed"], "skipped:", r["skipped"])
            continue
        seg = segment_arrays(
            r["t"], r["area"], r["speed"], r["finger_motion"], height=r.get("height")
        )
        rows.append((r, seg))
        if a.v:
            tr = [(round(s["grasp_time"], 2), round(s["release_time"], 2)) for s in r["truth"]]
            fd = [(round(s.grasp_time, 2), s.release_time and round(s.release_time, 2))
                  for s in seg.subtasks]  # fmt: skip
            print(r["seed"], r["description"], r["input"], "\n   true ", tr, "\n   found", fd)
            if len(tr) != len(fd):
                for w in seg.warnings:
                    print("     !", w)
    print(score_natural(rows))


if __name__ == "__main__":
    main()
