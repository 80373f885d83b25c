"""Benchmark: segmentation and repetition on a 10-minute 100 Hz synthetic recording.

Run: .venv/bin/python bench/bench_segmentation.py
     .venv/bin/python bench/bench_segmentation.py --natural 4500000-4500049 --work /tmp/issue15/eval

``--natural`` runs issue 15's suite instead: the simulator's "natural" scenario (people's
variations: aperture peaks at 50-80 % of the reach, releases into the next reach, partial
openings, regrasps in place, turns on the table, handovers, grasps and releases without a stop,
the hand resting on an object, 25-30 Hz keypoint input with dropouts, hand sizes and tempi,
releases by sliding off a cylinder with the grip unchanged, handovers on the move), simulated
once and cached in ``--work``. Evaluation seeds are 4500000+ (2400000+ and 3100000+ before the
slide-off and the moving handovers, now development); tuning seeds 2500000+
(tools/tuning/issue15_natural.py).

The recording comes from the synthetic task generator of tests/test_segmentation.py (minimum-jerk
hand moves, fingertip aperture model, white sensor noise), not from grasptrace.simulate. Prints
the median time of repeated runs of: compute_profiles (baseline), segment, detect_repetition,
and the accuracy on that recording and on a Monte-Carlo set of shorter random tasks.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_segmentation import make_task, monte_carlo_task  # noqa: E402

from grasptrace.profiles import compute_profiles  # noqa: E402
from grasptrace.repetition import detect_repetition  # noqa: E402
from grasptrace.segmentation import segment  # noqa: E402


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def match_repetition(rep, truth):
    tp, used, ferr, cyc, dstart = 0, set(), [], [], []
    for iv in rep.intervals:
        hits = [k for k, (s0, s1, _) in enumerate(truth) if iv.start < s1 and iv.end > s0]
        hits = [k for k in hits if k not in used]
        if hits:
            s0, s1, f = truth[hits[0]]
            used.add(hits[0])
            tp += 1
            ferr.append(abs(iv.frequency_hz - f) / f)
            cyc.append(iv.cycles - f * (s1 - s0))
            dstart.append(iv.start - s0)
    fp = len(rep.intervals) - tp
    fn = len(truth) - tp
    return tp, fp, fn, ferr, cyc, dstart


def natural_profiles(seeds, work: Path, *, verbose: bool = False) -> list[dict]:
    """Simulate the "natural" scenario for ``seeds`` (cached under ``work``) and return each
    recording's motion profiles and true breakpoints; seeds the simulator cannot build (no
    grasp of a drawn object for the drawn hand) are marked ``skipped``."""
    return suite_profiles([("natural", s) for s in seeds], work, verbose=verbose)


def save_profiles(bundle: Path, cache: Path, **extra) -> None:
    """The motion profiles of a recording bundle and its truth, saved as ``cache`` (.npz)."""
    import json

    from grasptrace.io import load_recording
    from grasptrace.track import hand_track

    rec = load_recording(bundle)
    track = hand_track(rec)
    origin = track.origin_W if track.global_motion else None
    p = compute_profiles(track.t, track.tips_W, origin)
    np.savez(
        cache,
        t=p.t,
        area=p.area,
        speed=np.zeros(0) if p.speed is None else p.speed,
        height=np.zeros(0) if p.height is None else p.height,
        finger_motion=p.finger_motion,
        truth=json.dumps(rec.truth),
        **extra,
    )


def suite_profiles(items, work: Path, *, verbose: bool = False) -> list[dict]:
    """Profiles and truth of simulated ``(scenario, seed)`` recordings, cached under ``work``
    (80 x 60 range images: the hand streams are drawn before the images, so they are those of
    the full-size recordings)."""
    import json
    import time

    out = []
    for scenario, seed in items:
        cache = work / f"{scenario}-{seed}.npz"
        if not cache.exists():
            from grasptrace.simulate import SimulationError, simulate

            t0 = time.perf_counter()
            bundle = work / f"{scenario}-{seed}"
            try:
                simulate(scenario, bundle, seed=seed, image_width=80, image_height=60,
                         overwrite=True)  # fmt: skip
            except SimulationError as exc:
                np.savez(cache, skipped=str(exc))
                continue
            t_sim = time.perf_counter() - t0
            save_profiles(bundle, cache, t_sim=t_sim)
            if verbose:
                print(f"simulated {seed} in {t_sim:.1f} s", flush=True)
        d = np.load(cache)
        if "skipped" in d:
            out.append({"seed": seed, "skipped": str(d["skipped"])})
            continue
        truth = json.loads(str(d["truth"]))
        height = d["height"] if "height" in d and d["height"].size else None
        out.append(
            {
                "seed": seed,
                "t": d["t"],
                "area": d["area"],
                "speed": d["speed"] if d["speed"].size else None,
                "finger_motion": d["finger_motion"],
                "height": height,
                "truth": truth["subtasks"],
                "description": truth["description"],
                "input": truth.get("input", "glove"),
                "t_sim": float(d["t_sim"]),
            }
        )
    return out


def score_natural(rows, *, match_s: float = 1.0) -> str:
    """Subtask count and breakpoint errors of (recording, segmentation) pairs; a found grasp
    matches the nearest unmatched true grasp within ``match_s``."""
    rows = [(r, s) for r, s in rows if "skipped" not in r]
    exact = sum(s.n == len(r["truth"]) for r, s in rows)
    ge, re_, n_true, n_found, n_match = [], [], 0, 0, 0
    for r, seg in rows:
        true = r["truth"]
        n_true += len(true)
        n_found += seg.n
        used = set()
        for s in seg.subtasks:
            cand = [
                (abs(s.grasp_time - tr["grasp_time"]), k)
                for k, tr in enumerate(true)
                if k not in used and abs(s.grasp_time - tr["grasp_time"]) <= match_s
            ]
            if not cand:
                continue
            _, k = min(cand)
            used.add(k)
            n_match += 1
            ge.append(abs(s.grasp_time - true[k]["grasp_time"]))
            if s.release_time is not None:
                re_.append(abs(s.release_time - true[k]["release_time"]))
            else:
                re_.append(float("inf"))  # a release missed counts as an unbounded error
    ge, re_ = np.array(ge), np.array(re_)

    def q(x, p):
        return float(np.percentile(x, p)) if x.size else float("nan")

    return (
        f"recordings {len(rows)}; exact subtask count {exact}/{len(rows)} "
        f"({exact / max(len(rows), 1):.1%}); subtasks true {n_true}, found {n_found}, matched "
        f"{n_match}\ngrasp |error| median {q(ge, 50):.3f} s, p90 {q(ge, 90):.3f} s; release "
        f"|error| median {q(re_, 50):.3f} s, p90 {q(re_, 90):.3f} s (matched subtasks)"
    )


def natural_suite(seeds, work: Path, *, simulate_only: bool = False) -> None:
    """Issue 15: the "natural" simulator scenario (people's variations) on ``seeds``."""
    import time

    from grasptrace.segmentation import segment_arrays

    recs = natural_profiles(seeds, work, verbose=True)
    skipped = [r["seed"] for r in recs if "skipped" in r]
    recs = [r for r in recs if "skipped" not in r]
    t_sim = [r["t_sim"] for r in recs]
    print(
        f"natural suite, seeds {seeds[0]}-{seeds[-1]}: {len(recs)} recordings "
        f"({sum(r['input'] == 'keypoints' for r in recs)} with keypoint input), "
        f"{sum(len(r['truth']) for r in recs)} subtasks; simulation (80 x 60 images) median "
        f"{np.median(t_sim):.1f} s per recording; seeds the simulator could not build: {skipped}"
    )
    if simulate_only:
        return
    rows, t_seg = [], []
    for r in recs:
        t0 = time.perf_counter()
        seg = segment_arrays(r["t"], r["area"], r["speed"], r["finger_motion"], height=r["height"])
        t_seg.append(time.perf_counter() - t0)
        rows.append((r, seg))
    print(score_natural(rows))
    print(f"segment_arrays: median {np.median(t_seg) * 1e3:.1f} ms per recording")
    kinds = {}
    for r, seg in rows:
        for kind in ("turn", "regrasp", "keypoints", "slide-off", "on the move"):
            if kind in r["description"] or r["input"] == kind:
                kinds.setdefault(kind, []).append((r, seg))
    for kind, sub in sorted(kinds.items()):
        n_ok = sum(seg.n == len(r["truth"]) for r, seg in sub)
        print(f"  recordings with {kind}: exact count {n_ok}/{len(sub)}")


def main():
    import argparse

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--natural", default="", help="seed range a-b of the natural suite")
    ap.add_argument("--work", default="/tmp/issue15/eval")
    ap.add_argument("--simulate-only", action="store_true")
    ap.add_argument(
        "--mixed", type=int, default=0, help="first seed of bench_accuracy's mixed suite"
    )
    ap.add_argument("--n", type=int, default=20, help="recordings of the mixed suite")
    args = ap.parse_args()
    if args.mixed:
        # bench_accuracy.py's mixed suite plan: even places cycle the paper's tasks and the
        # N-task, odd places the leaf scenarios.
        from grasptrace.segmentation import segment_arrays
        from grasptrace.simulate import SCENARIOS

        mixed = ["paper-cylinder", "paper-stick", "paper-screw", "ntask"]
        leaves = [s for s in SCENARIOS if s.startswith("grasp-")]
        items = [
            (mixed[(i // 2) % 4] if i % 2 == 0 else leaves[(i // 2) % len(leaves)], args.mixed + i)
            for i in range(args.n)
        ]
        work = Path(args.work)
        work.mkdir(parents=True, exist_ok=True)
        recs = [r for r in suite_profiles(items, work, verbose=True) if "skipped" not in r]
        rows = [
            (
                r,
                segment_arrays(
                    r["t"], r["area"], r["speed"], r["finger_motion"], height=r["height"]
                ),
            )
            for r in recs
        ]
        print(f"mixed suite, seeds {args.mixed}-{args.mixed + args.n - 1} (segmentation only)")
        print(score_natural(rows))
        return
    if args.natural:
        lo, hi = (int(x) for x in args.natural.split("-"))
        work = Path(args.work)
        work.mkdir(parents=True, exist_ok=True)
        natural_suite(list(range(lo, hi + 1)), work, simulate_only=args.simulate_only)
        return
    rng = np.random.default_rng(2024)
    task = make_task(rng, n_subtasks=36, screw=True)
    t = task["t"]
    print(
        f"recording: {t[-1]:.1f} s at 100 Hz, {t.size} frames, {len(task['grasp_times'])} subtasks"
    )

    t_prof, prof = median_time(lambda: compute_profiles(t, task["tips_W"], task["origin_W"]), 20)
    t_seg, seg = median_time(lambda: segment(prof), 20)
    intervals = [s.manipulation for s in seg.subtasks]
    t_rep, rep = median_time(lambda: detect_repetition(prof.t, prof.area, intervals), 3)
    n_frames = rep.times.size
    print(f"compute_profiles (baseline): median {t_prof * 1e3:.1f} ms (20 runs)")
    print(f"segment:                     median {t_seg * 1e3:.1f} ms (20 runs)")
    print(
        f"detect_repetition:           median {t_rep * 1e3:.0f} ms (3 runs), {n_frames} transforms"
    )

    ok = seg.n == len(task["grasp_times"])
    print(f"subtasks found {seg.n} / {len(task['grasp_times'])}")
    if ok:
        ge = np.abs(
            [s.grasp_time - g for s, g in zip(seg.subtasks, task["grasp_times"], strict=False)]
        )
        re = np.abs(
            [s.release_time - r for s, r in zip(seg.subtasks, task["release_times"], strict=False)]
        )
        print(f"grasp |error| median {np.median(ge):.3f} s, p90 {np.percentile(ge, 90):.3f} s")
        print(f"release |error| median {np.median(re):.3f} s, p90 {np.percentile(re, 90):.3f} s")
    tp, fp, fn, ferr, cyc, dstart = match_repetition(rep, task["repetitive"])
    cyc = np.abs(cyc)
    print(
        f"repetition: tp {tp} fp {fp} fn {fn}, frequency error median {np.median(ferr):.3%}, "
        f"cycles within +-1: {np.mean(cyc <= 1.0):.0%}, start |error| median "
        f"{np.median(np.abs(dstart)):.2f} s, p90 {np.percentile(np.abs(dstart), 90):.2f} s"
    )

    # Monte-Carlo over random short tasks (N = 1..4, screwing, aborted reaches, held at end).
    rng = np.random.default_rng(7)
    trials, exact, errs = 200, 0, []
    rtp = rfp = rfn = 0
    rferr, rcyc, rstart = [], [], []
    for _ in range(trials):
        tk = monte_carlo_task(rng)
        pr = compute_profiles(tk["t"], tk["tips_W"], tk["origin_W"])
        sg = segment(pr)
        if sg.n == len(tk["grasp_times"]):
            exact += 1
            errs += [s.grasp_time - g for s, g in zip(sg.subtasks, tk["grasp_times"], strict=False)]
            errs += [
                s.release_time - r
                for s, r in zip(sg.subtasks, tk["release_times"], strict=False)
                if s.release_time is not None
            ]
        rp = detect_repetition(pr.t, pr.area, [s.manipulation for s in sg.subtasks])
        a, b, c, fe, cy, ds = match_repetition(rp, tk["repetitive"])
        rtp, rfp, rfn = rtp + a, rfp + b, rfn + c
        rferr += fe
        rcyc += cy
        rstart += ds
    errs = np.abs(errs)
    f1 = 2 * rtp / max(2 * rtp + rfp + rfn, 1)
    print(
        f"Monte-Carlo {trials} tasks: exact count {exact / trials:.1%}; breakpoint |error| "
        f"median {np.median(errs):.3f} s, p90 {np.percentile(errs, 90):.3f} s"
    )
    print(
        f"Monte-Carlo repetition: tp {rtp} fp {rfp} fn {rfn} F1 {f1:.3f}; frequency error median "
        f"{np.median(rferr):.2%}; cycles within +-1: {np.mean(np.abs(rcyc) <= 1):.0%}; start "
        f"|error| median {np.median(np.abs(rstart)):.2f} s, p90 "
        f"{np.percentile(np.abs(rstart), 90):.2f} s"
    )


if __name__ == "__main__":
    main()
