"""Repetition detection on simulated screw tasks and tasks without repetition (issue 19).

Run:  .venv/bin/python bench/bench_repetition.py [--seed 2100000] [--n-screw 24] [--n-other 24]

Every recording is a full simulated bundle (``grasptrace.simulate``), loaded and run through the
real hand track, motion profiles and segmentation (the pipeline's Pass 1); the profiles (area,
manipulation phases) and the truth are cached under ``--work`` so that the three detectors are
compared on the same profiles in the same run:

- ``cycles``: the default :func:`grasptrace.repetition.detect_repetition` (``method="cycles"``);
- ``paper``: the paper's spectrogram rule (``RepetitionConfig(method="paper")``);
- ``autocorrelation``: a plain baseline: per manipulation phase, the detrended area's
  normalized autocorrelation; repetitive when its highest peak (between the lag of
  ``max_frequency_hz`` and a third of the phase) exceeds 0.5; frequency 1 / lag, the whole
  phase as the interval, cycles = duration / lag.

Suites (seeds ``seed``, ``seed + 1``, ...): screw tasks with the strokes at 0.3–2 Hz, 3–10
strokes, the first stroke 0–1 s after the grasp (about a third within 0.3 s), a regrip pause
of 0.3–1 s after a stroke with probability 0.3 and a stroke-to-stroke period s.d. of 8 %; tasks
without repetition cycling through carrying (cylinder, N-task), insertion (stick), sliding
(a pushed box), a touch without grasp, a single turn of the cap (1–2 strokes) and a held
object with three times the usual tremor and sway. The range images are rendered at 160 × 120
(the repetition analysis never reads them).

Seeds: 2000000+ were used for tuning; 2100000+ were the evaluation seeds of issue 19's first
session, 4100000+ (simulated once, 2026-12-22) those of its second (the cycle chain).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import sys
import time

import numpy as np
from bench_accuracy import time_limit  # one SIGALRM time limit for the benchmarks

from grasptrace.config import Config
from grasptrace.io import load_recording
from grasptrace.profiles import compute_profiles
from grasptrace.repetition import RepetitionConfig, detect_repetition
from grasptrace.segmentation import segment
from grasptrace.simulate.scenarios import simulate
from grasptrace.track import hand_track

SCREW = {
    "screw_hz": (0.3, 2.0),
    "screw_cycles": (3, 10),
    "screw_lead_s": (0.0, 1.0),
    "screw_pause_probability": 0.3,
    "screw_pause_s": (0.3, 1.0),
    "screw_period_jitter": 0.08,
}
OTHER = [
    ("paper-cylinder", {}),  # carrying
    ("paper-stick", {}),  # insertion
    ("grasp-unknown", {}),  # sliding a pushed box
    ("paper-screw", {**SCREW, "screw_cycles": (1, 2)}),  # a turn of one or two strokes
    ("ntask", {}),  # several pick-and-places
    ("grasp-none", {}),  # a touch without a grasp
    ("grasp-volar.cylindrical.type1", {"tremor": 3.0}),  # held with a strong tremor
    ("grasp-nonvolar.fingertip.circular.disc", {}),
]
IMAGES = {"image_width": 160, "image_height": 120}


SIM_TIMEOUT_S = 120  # a seed whose grasp the simulator cannot build in this time is skipped


def plan(seed: int, n_screw: int, n_other: int) -> list[tuple[str, str, int, dict]]:
    out = [("screw", "paper-screw", seed + i, SCREW) for i in range(n_screw)]
    for i in range(n_other):
        sc, ov = OTHER[i % len(OTHER)]
        out.append(("other", sc, seed + 50_000 + i, ov))
    return out


def profiles_of(work: pathlib.Path, kind: str, scenario: str, seed: int, overrides: dict):
    """Simulate (cached) and run Pass 1 (cached): t, area, phases and the true repetitions."""
    cache = work / "profiles" / f"{scenario}-{seed}.npz"
    if cache.is_file():
        z = np.load(cache, allow_pickle=False)
        return {
            "t": z["t"],
            "area": z["area"],
            "phases": [tuple(p) for p in z["phases"]],
            "truth": json.loads(str(z["truth"])),
        }
    bundle = work / "sims" / f"{scenario}-{seed}"
    if not (bundle / "truth.json").is_file():
        with time_limit(SIM_TIMEOUT_S):
            simulate(scenario, bundle, seed=seed, overwrite=True, **overrides, **IMAGES)
    rec = load_recording(bundle)
    cfg = Config()
    track = hand_track(rec)
    origin = track.origin_W if track.global_motion else None
    prof = compute_profiles(track.t, track.tips_W, origin, cfg.profiles)
    seg = segment(prof, cfg.segmentation)
    phases = [st.manipulation for st in seg.subtasks]
    truth = [s["repetitive"] for s in rec.truth["subtasks"] if s.get("repetitive")]
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        cache,
        t=prof.t,
        area=prof.area,
        phases=np.array(phases, dtype=float).reshape(-1, 2),
        truth=json.dumps(truth),
    )
    return {"t": prof.t, "area": prof.area, "phases": phases, "truth": truth}


def autocorrelation_baseline(t, area, phases, *, f_max=3.0, threshold=0.5, p_min=3.0):
    """The plain baseline: one normalized autocorrelation per phase (see the module doc)."""
    dt = float(t[1] - t[0])
    out = []
    for a0, a1 in phases:
        sel = (t >= a0) & (t <= a1)
        x = area[sel]
        n = x.size
        if n < 8:
            continue
        k = np.arange(n) - 0.5 * (n - 1)
        x = x - x.mean() - (x @ k) / (k @ k) * k
        spec = np.fft.rfft(x, 2 * n)
        ac = np.fft.irfft(np.abs(spec) ** 2)[:n]
        if ac[0] <= 0:
            continue
        r = ac / ac[0] * n / np.maximum(n - np.arange(n), 1)  # unbiased
        lo = max(1, int(np.ceil(1.0 / (f_max * dt))))
        hi = int((a1 - a0) / p_min / dt)
        if hi <= lo + 1:
            continue
        seg = r[lo : hi + 1]
        inner = (seg[1:-1] > seg[:-2]) & (seg[1:-1] >= seg[2:])
        if not inner.any():
            continue
        cand = np.flatnonzero(inner) + 1
        j = cand[np.argmax(seg[cand])]
        if seg[j] < threshold:
            continue
        lag = (lo + j) * dt
        out.append({"start": a0, "end": a1, "frequency_hz": 1.0 / lag, "cycles": (a1 - a0) / lag})
    return out


def detect(name: str, p: dict) -> list[dict]:
    if not p["phases"]:
        return []
    if name == "autocorrelation":
        return autocorrelation_baseline(p["t"], p["area"], p["phases"])
    cfg = RepetitionConfig(method=name)
    rep = detect_repetition(p["t"], p["area"], p["phases"], cfg)
    return [
        {"start": iv.start, "end": iv.end, "frequency_hz": iv.frequency_hz, "cycles": iv.cycles}
        for iv in rep.intervals
    ]


def score(rows: list[tuple[str, list, list]]) -> dict:
    """TP/FP/FN over true repetitions; frequency error and cycles of the found ones."""
    tp = fp = fn = 0
    neg_fp = 0
    ferr, cyc_ok, dstart = [], 0, []
    for kind, truth, found in rows:
        used = set()
        for tr in truth:
            hits = [
                i
                for i, iv in enumerate(found)
                if iv["start"] < tr["end_time"] and iv["end"] > tr["start_time"]
            ]
            if not hits:
                fn += 1
                continue
            tp += 1
            used.update(hits)
            best = max(hits, key=lambda i: found[i]["end"] - found[i]["start"])
            ferr.append(abs(found[best]["frequency_hz"] / tr["frequency_hz"] - 1.0))
            dstart.append(min(found[i]["start"] for i in hits) - tr["start_time"])
            cyc_ok += abs(sum(found[i]["cycles"] for i in hits) - tr["cycles"]) <= 1.0
        extra = len(found) - len(used)
        fp += extra
        neg_fp += kind == "other" and extra > 0
    f1 = 2 * tp / (2 * tp + fp + fn) if (tp + fp + fn) else 1.0
    return {
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "f1": f1,
        "ferr_median": statistics.median(ferr) if ferr else float("nan"),
        "cycles_ok": cyc_ok,
        "neg_fp": neg_fp,
        "start_abs_median": statistics.median(np.abs(dstart)) if dstart else float("nan"),
        "start_abs_p90": float(np.percentile(np.abs(dstart), 90)) if dstart else float("nan"),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=2100000, help="first seed (evaluation: 2100000)")
    ap.add_argument("--n-screw", type=int, default=24)
    ap.add_argument("--n-other", type=int, default=24)
    ap.add_argument("--work", type=pathlib.Path, default=pathlib.Path("/tmp/issue19"))
    ap.add_argument("--simulate-only", action="store_true")
    ap.add_argument("--part", default="0/1", help="i/k: simulate only every k-th recording")
    ap.add_argument("--details", action="store_true", help="one line per true repetition")
    args = ap.parse_args(argv)
    part, parts = (int(v) for v in args.part.split("/"))
    todo = plan(args.seed, args.n_screw, args.n_other)
    profs, skipped = [], []
    t0 = time.perf_counter()
    for i, (kind, sc, seed, ov) in enumerate(todo):
        if args.simulate_only and i % parts != part:
            continue
        try:
            profs.append((kind, sc, seed, profiles_of(args.work, kind, sc, seed, ov)))
        except Exception as exc:  # noqa: BLE001 - a seed the simulator cannot build is listed
            skipped.append(f"{sc} seed {seed}: {type(exc).__name__}: {exc}")
    print(f"{len(profs)} recordings ready in {time.perf_counter() - t0:.0f} s", flush=True)
    if args.simulate_only:
        return 0
    n_s = sum(k == "screw" for k, *_ in profs)
    n_o = len(profs) - n_s
    n_rep = sum(len(p["truth"]) for *_, p in profs)
    print(
        f"seeds {args.seed}+: {n_s} screw tasks ({n_rep} true repetitions), {n_o} tasks "
        f"without repetition"
    )
    for name in ("cycles", "paper", "autocorrelation"):
        rows, t1 = [], time.perf_counter()
        for kind, sc, seed, p in profs:
            found = detect(name, p)
            rows.append((kind, p["truth"], found))
            if args.details and (p["truth"] or found):
                tr = p["truth"][0] if p["truth"] else None
                desc = (
                    f"true {tr['frequency_hz']:.2f} Hz x{tr['cycles']} "
                    f"{tr['start_time']:.1f}-{tr['end_time']:.1f} s"
                    if tr
                    else "true none"
                )
                ph = ", ".join(f"{a:.1f}-{b:.1f}" for a, b in p["phases"])
                fd = "; ".join(
                    f"{iv['frequency_hz']:.2f} Hz {iv['cycles']:.1f} cyc "
                    f"{iv['start']:.1f}-{iv['end']:.1f}"
                    for iv in found
                )
                print(f"  {name:15s} {sc}-{seed}: {desc}; phases {ph}; found {fd or 'none'}")
        s = score(rows)
        print(
            f"{name:15s}: TP {s['tp']} FP {s['fp']} FN {s['fn']} F1 {s['f1']:.3f}; frequency "
            f"error median {100 * s['ferr_median']:.2f} %; cycles within +-1: "
            f"{s['cycles_ok']}/{s['tp']}; start |error| median {s['start_abs_median']:.2f} s, "
            f"p90 {s['start_abs_p90']:.2f} s; tasks without repetition with a detection: "
            f"{s['neg_fp']}/{n_o}  ({time.perf_counter() - t1:.1f} s)"
        )
    if skipped:
        print(f"skipped ({len(skipped)}):")
        for s in skipped:
            print("  " + s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
