"""Dev harness for Pass 1: simulate, segment, detect repetition and compare with truth.json.

Run:  .venv/bin/python tools/tuning/dev_segmentation_sim.py [--seeds 1-5] [--leaf-seeds 1-2]
      [--scenarios paper-cylinder,paper-screw] --work DIR [--pillow] [-v]

Tuning seeds must stay below 100000 (``bench/bench_accuracy.py`` uses seeds from 100000 on).
Bundles are simulated once with small range images (80 × 60: the hand and glove streams are
drawn before the images, so they are the same as at full size) and cached in ``--work``,
together with their motion profiles (``_profiles.npz``). Each recording prints one line:
the subtask counts (found/true), the grasp and release time errors of the matched subtasks
(a found grasp within 1 s of a true one), and the repetition found vs. true. A summary per
scenario follows, with the targets of issues 3 and 5.

``--pillow`` also imports and segments the Qualisys pillow recording
(``../shared/data/qualisys-hand-pillow`` beside the repository; 21 reach–grasp–release cycles).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import pathlib
import statistics
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "bench"))
from bench_segmentation import save_profiles  # noqa: E402

from grasptrace.repetition import detect_repetition
from grasptrace.segmentation import segment_arrays

# ../shared beside the repository root
PILLOW = (pathlib.Path(__file__).resolve().parents[3] / "shared" / "data" / "qualisys-hand-pillow"
          / "recording.tsv")  # fmt: skip
MAIN = ["paper-cylinder", "paper-stick", "paper-screw", "ntask"]


def seed_range(text: str) -> list[int]:
    """Seeds from "1-5" or "1,3,7" (inclusive ranges)."""
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    if any(s >= 100000 for s in out):
        raise SystemExit("tuning seeds must be < 100000 (seeds >= 100000 are the benchmark's)")
    return out


def profiles_of(path: pathlib.Path) -> dict:
    """Motion profiles of a bundle (cached in ``_profiles.npz`` beside it) and its truth."""
    cache = path / "_profiles.npz"
    if not cache.exists():
        save_profiles(path, cache)
    d = np.load(cache)
    return {
        "t": d["t"],
        "area": d["area"],
        "speed": d["speed"] if d["speed"].size else None,
        "finger_motion": d["finger_motion"],
        "truth": json.loads(str(d["truth"])),
    }


def match(found: list[float], true: list[float], tol: float) -> list[tuple[int, int]]:
    """Greedy one-to-one matching of times within ``tol`` s, closest pairs first."""
    cand = sorted(
        (abs(f - g), i, j)
        for i, f in enumerate(found)
        for j, g in enumerate(true)
        if abs(f - g) <= tol
    )
    used_i, used_j, out = set(), set(), []
    for _, i, j in cand:
        if i not in used_i and j not in used_j:
            used_i.add(i)
            used_j.add(j)
            out.append((i, j))
    return out


def evaluate(prof: dict) -> dict:
    """Segment and detect repetition; compare with the truth."""
    t = prof["t"]
    seg = segment_arrays(t, prof["area"], prof["speed"], prof["finger_motion"])
    if seg.n:
        intervals = [s.manipulation for s in seg.subtasks]
    else:
        intervals = [(t[0], t[-1])]
    rep = detect_repetition(t, prof["area"], intervals)
    by_sub = collections.defaultdict(list)
    for iv in rep.intervals:
        by_sub[iv.phase_index].append(iv)
    truth = prof["truth"] or {"subtasks": []}
    true_st = truth["subtasks"]
    pairs = match([s.grasp_time for s in seg.subtasks], [s["grasp_time"] for s in true_st], 1.0)
    rows = []
    for i, j in pairs:
        f, tr = seg.subtasks[i], true_st[j]
        rows.append(
            {
                "grasp_err": f.grasp_time - tr["grasp_time"],
                "release_err": None
                if f.release_time is None
                else f.release_time - tr["release_time"],
                "rep_true": tr.get("repetitive"),
                "rep_found": by_sub.get(i, []) if seg.n else [],
            }
        )
    return {"seg": seg, "rep": rep, "n_true": len(true_st), "rows": rows}


def describe(name: str, ev: dict) -> str:
    seg = ev["seg"]
    parts = [f"{name:48s} n {seg.n}/{ev['n_true']}"]
    for r in ev["rows"]:
        rel = "held" if r["release_err"] is None else f"{r['release_err']:+.2f}"
        txt = f" g{r['grasp_err']:+.2f} r{rel}"
        rt, rf = r["rep_true"], r["rep_found"]
        if rt or rf:
            tf = f"{rt['frequency_hz']:.2f}Hz" if rt else "-"
            ff = ",".join(f"{iv.frequency_hz:.2f}Hz×{iv.cycles:.1f}" for iv in rf) or "-"
            tc = f"×{rt['frequency_hz'] * (rt['end_time'] - rt['start_time']):.1f}" if rt else ""
            txt += f" rep[{tf}{tc} vs {ff}]"
        parts.append(txt)
    extra = [s.grasp_time for s in seg.subtasks]
    parts.append(f"  grasps {[round(x, 2) for x in extra]}")
    return "".join(parts)


def summarize(label: str, evs: list[dict]) -> str:
    n = len(evs)
    exact = sum(e["seg"].n == e["n_true"] for e in evs)
    g = [abs(r["grasp_err"]) for e in evs for r in e["rows"]]
    rl = [abs(r["release_err"]) for e in evs for r in e["rows"] if r["release_err"] is not None]
    tp = fp = fn = 0
    ferr, cyc_ok, cyc_n = [], 0, 0
    for e in evs:
        for r in e["rows"]:
            rt, rf = r["rep_true"], r["rep_found"]
            if rt and rf:
                tp += 1
                best = max(rf, key=lambda iv: iv.end - iv.start)
                ferr.append(abs(best.frequency_hz - rt["frequency_hz"]) / rt["frequency_hz"])
                true_cycles = rt["frequency_hz"] * (rt["end_time"] - rt["start_time"])
                cyc_n += 1
                cyc_ok += abs(sum(iv.cycles for iv in rf) - true_cycles) <= 1.0
            elif rt:
                fn += 1
            elif rf:
                fp += 1

    def q(x, p):
        return float(np.percentile(x, p)) if x else float("nan")

    f1 = 2 * tp / (2 * tp + fp + fn) if (tp + fp + fn) else float("nan")
    s = (
        f"{label:34s} rec {n:3d}  exact {exact}/{n}  grasp med {q(g, 50):.3f} p90 {q(g, 90):.3f}"
        f"  release med {q(rl, 50):.3f} p90 {q(rl, 90):.3f} (n {len(rl)})"
        f"  rep TP {tp} FP {fp} FN {fn} F1 {f1:.2f}"
    )
    if ferr:
        s += f" ferr med {100 * statistics.median(ferr):.1f}% cycles±1 {cyc_ok}/{cyc_n}"
    return s


def pillow(work: pathlib.Path, verbose: bool) -> None:
    if not PILLOW.exists():
        print(f"pillow: {PILLOW} absent, skipped")
        return
    out = work / "pillow"
    if not (out / "recording.toml").exists():
        subprocess.run(
            [sys.executable, "-m", "grasptrace", "import", "qualisys", str(PILLOW), "-o",
             str(out), "--force", "-q"],
            check=True,
        )  # fmt: skip
    prof = profiles_of(out)
    ev = evaluate(prof)
    seg = ev["seg"]
    held = [s.manipulation[1] - s.manipulation[0] for s in seg.subtasks]
    print(
        f"pillow: {seg.n} subtasks (expected 21); repetition intervals {len(ev['rep'].intervals)}"
    )
    print("  grasps  ", [round(s.grasp_time, 2) for s in seg.subtasks])
    print("  releases", [None if s.release_time is None else round(s.release_time, 2)
                         for s in seg.subtasks])  # fmt: skip
    if held:
        print(f"  manipulation durations: min {min(held):.2f} s, median "
              f"{statistics.median(held):.2f} s, max {max(held):.2f} s")  # fmt: skip
    if verbose:
        for w in seg.warnings:
            print("  warning:", w)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-5", help="seeds of the paper and N-task scenarios")
    ap.add_argument("--leaf-seeds", default="1-2", help="seeds of the grasp-<leaf> scenarios")
    ap.add_argument("--scenarios", default=None, help="comma-separated subset")
    ap.add_argument("--work", required=True, type=pathlib.Path, help="bundle cache folder")
    ap.add_argument("--no-simulate", action="store_true", help="use cached bundles only")
    ap.add_argument("--pillow", action="store_true", help="also the Qualisys pillow recording")
    ap.add_argument("-v", "--verbose", action="store_true", help="print the warnings")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from grasptrace.simulate import SCENARIOS, SimulationError, simulate

    work = pathlib.Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    leaves = [s for s in SCENARIOS if s.startswith("grasp-")]
    wanted = None if args.scenarios is None else set(args.scenarios.split(","))
    plan = [(s, k) for k in seed_range(args.seeds) for s in MAIN]
    plan += [(s, k) for k in seed_range(args.leaf_seeds) for s in leaves]
    if wanted is not None:
        plan = [(s, k) for s, k in plan if s in wanted]
    groups: dict[str, list[dict]] = collections.defaultdict(list)
    for scenario, seed in plan:
        path = work / f"{scenario}-{seed}"
        if not (path / "recording.toml").exists():
            if args.no_simulate or (work / f"{scenario}-{seed}.failed").exists():
                continue
            t0 = time.perf_counter()
            try:
                simulate(scenario, path, seed=seed, image_width=80, image_height=60)
            except SimulationError as exc:
                (work / f"{scenario}-{seed}.failed").write_text(str(exc))
                print(f"{scenario}-{seed}: simulation failed: {exc}")
                continue
            print(f"  (simulated {path.name} in {time.perf_counter() - t0:.0f} s)")
        ev = evaluate(profiles_of(path))
        print(describe(path.name, ev))
        if args.verbose:
            for w in ev["seg"].warnings + ev["rep"].warnings:
                print("    warning:", w)
        groups[scenario if scenario in MAIN else "grasp-*"].append(ev)
    print()
    for label, evs in groups.items():
        print(summarize(label, evs))
    print(summarize("all", [e for v in groups.values() for e in v]))
    if args.pillow:
        pillow(work, args.verbose)
    return 0


if __name__ == "__main__":
    sys.exit(main())
