"""Accuracy of the three passes on simulated recordings with unseen seeds (issues 3, 4, 5).

Run:  .venv/bin/python bench/bench_accuracy.py [--n 40] [--seed 100000] [--work DIR]

For each recording: simulate (seeded; seeds from 100000 on are used by no test), analyze, and
compare with truth.json:
- Pass 1: subtask count, grasp/release time errors, object pose before the task (position;
  orientation modulo the object's symmetry);
- Pass 2: grasp leaf and power/precision, with and without the re-orientation search;
- Pass 3: pose after the task (predicted and refined), object trajectory during manipulation,
  repetition (detection F1, frequency, cycles), and end-to-end time shares.
Peers, same profiles: ruptures' PELT change points (when installed) for the breakpoint F1.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import json
import os
import pathlib
import signal
import statistics
import sys
import tempfile
import time

import numpy as np
from scipy.spatial.transform import Rotation

from grasptrace.config import Config, GraspConfig
from grasptrace.io import load_recording
from grasptrace.pipeline import analyze
from grasptrace.simulate import SCENARIOS, SimulationError, simulate

# --------------------------------------------------------------------------- symmetry-aware error


def symmetry_of(mesh) -> tuple[str, np.ndarray | list[np.ndarray]]:
    """("axis", axis in O) for a rotationally symmetric object, else ("discrete", rotations).

    A rotation S about the centre of mass is a symmetry when points sampled on the surface,
    rotated by S, lie within 1.5 % of the diagonal of a dense sample of the surface.
    """
    from scipy.spatial import cKDTree

    w, V = np.linalg.eigh(mesh.moment_inertia)
    rel = np.abs(np.diff(w)) / max(w.max(), 1e-18)
    dense = np.asarray(mesh.sample(30000))
    probe = dense[:: max(1, len(dense) // 2000)]
    centre = mesh.center_mass
    tree = cKDTree(dense)
    tol = 0.015 * float(np.linalg.norm(mesh.extents))

    def is_symmetry(R: np.ndarray) -> bool:
        d, _ = tree.query((probe - centre) @ R.T + centre)
        return float(np.mean(d)) < tol

    for i, equal in ((2, rel[0] < 0.02), (0, rel[1] < 0.02)):
        if equal:
            axis = V[:, i]
            if is_symmetry(Rotation.from_rotvec(axis * np.deg2rad(37.0)).as_matrix()):
                return "axis", axis
    sym = [np.eye(3)]
    for i in range(3):
        R = Rotation.from_rotvec(V[:, i] * np.pi).as_matrix()
        if is_symmetry(R):
            sym.append(R)
    return "discrete", sym


def rotation_error_deg(R_est: np.ndarray, R_true: np.ndarray, symmetry) -> float:
    kind, data = symmetry
    if kind == "axis":
        a = R_est @ data
        b = R_true @ data
        return float(np.degrees(np.arccos(np.clip(abs(a @ b), -1, 1))))
    errs = [Rotation.from_matrix(R_est.T @ R_true @ S).magnitude() for S in data]
    return float(np.degrees(min(errs)))


def pose_errors(T_est, T_true, mesh_centre_O, symmetry) -> tuple[float, float]:
    """Position error of the object's centre (m) and orientation error (deg)."""
    T_est, T_true = np.asarray(T_est), np.asarray(T_true)
    c_est = T_est[:3, :3] @ mesh_centre_O + T_est[:3, 3]
    c_true = T_true[:3, :3] @ mesh_centre_O + T_true[:3, 3]
    return float(np.linalg.norm(c_est - c_true)), rotation_error_deg(
        T_est[:3, :3], T_true[:3, :3], symmetry
    )


# --------------------------------------------------------------------------- matching


def match(found: list[float], true: list[float], tol: float) -> list[tuple[int, int]]:
    """Greedy one-to-one matching of times within tol, closest first."""
    pairs = sorted(
        (abs(f - t), i, j)
        for i, f in enumerate(found)
        for j, t in enumerate(true)
        if abs(f - t) <= tol
    )
    used_i, used_j, out = set(), set(), []
    for _, i, j in pairs:
        if i not in used_i and j not in used_j:
            used_i.add(i)
            used_j.add(j)
            out.append((i, j))
    return out


def f1(n_match: int, n_found: int, n_true: int) -> float:
    if n_found + n_true == 0:
        return 1.0
    return 2 * n_match / (n_found + n_true)


PELT_PENALTIES = (1.0, 3.0, 10.0, 30.0)


def pelt_breakpoints(t, signals, penalty: float) -> list[float]:
    """Change points by ruptures' PELT (l2 cost) on z-scored signals stacked as columns."""
    import ruptures

    x = np.column_stack([np.asarray(s, dtype=float) for s in signals])
    x = (x - x.mean(axis=0)) / (x.std(axis=0) + 1e-12)
    step = max(1, int(round(len(t) / 2000)))
    algo = ruptures.Pelt(model="l2", min_size=max(2, int(0.3 / (t[1] - t[0]) / step)))
    bkps = algo.fit(x[::step]).predict(pen=penalty)
    return [float(t[min(b * step, len(t) - 1)]) for b in bkps[:-1]]


# --------------------------------------------------------------------------- one recording


def _orientation_errors(rec_path: pathlib.Path, an, f) -> dict:
    """The measured and the corrected hand's orientation error against the truth at the grasp
    frame, degrees: what re-orientation exists to reduce (issue 16)."""
    truth_file = rec_path / "truth" / "hand.csv"
    if not truth_file.is_file():
        return {}
    from grasptrace.transforms import transform_from_pos_quat_wxyz

    ref = np.loadtxt(truth_file, delimiter=",", skiprows=1, ndmin=2)
    k = f.grasp_frame
    t = float(an.track.t[k])
    i = int(np.clip(np.searchsorted(ref[:, 0], t), 0, len(ref) - 1))
    R_true = transform_from_pos_quat_wxyz(ref[i, 1:4], ref[i, 4:8])[:3, :3]
    R_meas = an.track.T_W_Hs[k][:3, :3]
    reo = None if f.grasp is None else f.grasp.reorientation
    C = np.eye(3) if reo is None else reo.T_W_correction[:3, :3]

    def angle(R: np.ndarray) -> float:
        return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))

    return {
        "ori_err_before": angle(R_meas @ R_true.T),
        "ori_err_after": angle(C @ R_meas @ R_true.T),
    }


def evaluate(rec_path: pathlib.Path, config: Config) -> dict:
    rec = load_recording(rec_path)
    truth = rec.truth
    t0 = time.perf_counter()
    an = analyze(rec, config)
    seconds = time.perf_counter() - t0
    meshes = {o.name: o.mesh for o in rec.objects}
    true_st = truth["subtasks"]
    found = an.subtasks
    pairs = match([s.grasp_time for s in found], [s["grasp_time"] for s in true_st], 1.0)
    out = {
        "recording": rec_path.name,
        "scenario": truth["scenario"],
        "n_true": len(true_st),
        "n_found": len(found),
        "seconds": seconds,
        "timings": an.timings,
        "duration": rec.duration,
        "pairs": [],
        "pelt": None,
        "breakpoints_found": [x for s in found for x in (s.grasp_time, s.release_time) if x],
        "breakpoints_true": [x for s in true_st for x in (s["grasp_time"], s["release_time"])],
    }
    for i, j in pairs:
        f, tr = found[i], true_st[j]
        row = {
            "grasp_err": abs(f.grasp_time - tr["grasp_time"]),
            "release_err": None
            if f.release_time is None
            else abs(f.release_time - tr["release_time"]),
            "leaf_true": tr["grasp"],
            "leaf_found": f.grasp_id,
            "class_true": tr.get("grasp_class"),
            "class_found": f.grasp_class,
            "object_true": tr["object"],
            "object_found": f.object_name,
            "repetitive_true": tr.get("repetitive"),
            "repetitive_found": [dataclasses.asdict(iv) for iv in f.repetitive],
            "dominant_true": (tr.get("motion") or {}).get("dominant"),
            "dominant_found": None if f.motion is None else f.motion.dominant,
        }
        row.update(_orientation_errors(rec_path, an, f))
        mesh = meshes.get(tr["object"])
        if mesh is not None and f.object_name == tr["object"]:
            sym = symmetry_of(mesh)
            centre = mesh.center_mass
            if f.T_before is not None:
                row["before_pos"], row["before_rot"] = pose_errors(
                    f.T_before, tr["T_world_object_before"], centre, sym
                )
            if f.T_after_predicted is not None and tr.get("T_world_object_after"):
                row["after_pred_pos"], row["after_pred_rot"] = pose_errors(
                    f.T_after_predicted, tr["T_world_object_after"], centre, sym
                )
            if f.T_after is not None and tr.get("T_world_object_after"):
                row["after_pos"], row["after_rot"] = pose_errors(
                    f.T_after, tr["T_world_object_after"], centre, sym
                )
            traj = (tr.get("motion") or {}).get("trajectory_file")
            if f.motion is not None and traj and (rec_path / traj).is_file():
                ref = np.loadtxt(rec_path / traj, delimiter=",", skiprows=1, ndmin=2)
                tt = rec.t[f.motion.frames]
                ok = (tt >= ref[0, 0]) & (tt <= ref[-1, 0])
                if ok.any():
                    from grasptrace.transforms import transform_from_pos_quat_wxyz

                    k = np.clip(np.searchsorted(ref[:, 0], tt[ok]), 0, len(ref) - 1)
                    T_ref = transform_from_pos_quat_wxyz(ref[k, 1:4], ref[k, 4:8])
                    c_ref = np.einsum("nij,j->ni", T_ref[:, :3, :3], centre) + T_ref[:, :3, 3]
                    T_f = f.motion.T_W_Os[ok]
                    c_f = np.einsum("nij,j->ni", T_f[:, :3, :3], centre) + T_f[:, :3, 3]
                    row["traj_err_median"] = float(np.median(np.linalg.norm(c_f - c_ref, axis=1)))
        out["pairs"].append(row)
    out["unmatched_found"] = len(found) - len(pairs)
    out["unmatched_true"] = len(true_st) - len(pairs)
    try:
        p = an.profiles
        if p.speed is not None:
            # the peer gets the same profiles (area, speed, sweep rate), every penalty tried
            out["pelt"] = {
                str(pen): pelt_breakpoints(p.t, [p.area, p.speed, p.sweep_rate], pen)
                for pen in PELT_PENALTIES
            }
    except ImportError:
        out["pelt"] = None
    return out


# --------------------------------------------------------------------------- report


def pct(values, q):
    return float(np.percentile(values, q)) if values else float("nan")


def summarize(rows: list[dict], label: str) -> list[str]:
    lines = [f"### {label}", ""]
    n = len(rows)
    if n == 0:
        return lines + ["- no recordings in this suite (its count was 0)", ""]
    exact = sum(r["n_found"] == r["n_true"] for r in rows)
    pairs = [p for r in rows for p in r["pairs"]]
    g = [p["grasp_err"] for p in pairs]
    rl = [p["release_err"] for p in pairs if p["release_err"] is not None]
    lines.append(
        f"- recordings: {n}; exact subtask count: {exact}/{n} ({100 * exact / max(n, 1):.0f} %)"
    )
    lines.append(
        f"- subtasks: {sum(r['n_true'] for r in rows)} true, {sum(r['n_found'] for r in rows)}"
        f" found, {len(pairs)} matched (grasp within 1 s)"
    )
    if g:
        lines.append(
            f"- grasp time error: median {statistics.median(g):.3f} s, p90 {pct(g, 90):.3f} s;"
            f" release: median {statistics.median(rl) if rl else float('nan'):.3f} s,"
            f" p90 {pct(rl, 90):.3f} s"
        )
    bp = [p["before_pos"] for p in pairs if "before_pos" in p]
    br = [p["before_rot"] for p in pairs if "before_rot" in p]
    if bp:
        lines.append(
            f"- object before: position median {1000 * statistics.median(bp):.1f} mm"
            f" (p90 {1000 * pct(bp, 90):.1f}), orientation median {statistics.median(br):.2f}°"
            f" (p90 {pct(br, 90):.1f}°), n = {len(bp)}"
        )
    obj_ok = sum(p["object_found"] == p["object_true"] for p in pairs)
    lines.append(f"- moved object identified: {obj_ok}/{len(pairs)}")
    ob = [p["ori_err_before"] for p in pairs if "ori_err_before" in p]
    oa = [p["ori_err_after"] for p in pairs if "ori_err_after" in p]
    if ob:
        closer = sum(a < b for a, b in zip(oa, ob, strict=True))
        lines.append(
            f"- hand orientation error against the truth at the grasp frame: measured median"
            f" {statistics.median(ob):.2f}° (p90 {pct(ob, 90):.1f}°), corrected median"
            f" {statistics.median(oa):.2f}° (p90 {pct(oa, 90):.1f}°); corrected closer to the"
            f" truth in {closer}/{len(ob)} ({100 * closer / len(ob):.0f} %)"
        )
    leaf_ok = sum(p["leaf_found"] == p["leaf_true"] for p in pairs)
    cls_ok = sum(p["class_found"] == p["class_true"] for p in pairs)
    lines.append(
        f"- grasp leaf accuracy: {leaf_ok}/{len(pairs)}"
        f" ({100 * leaf_ok / max(len(pairs), 1):.0f} %);"
        f" power/precision: {cls_ok}/{len(pairs)} ({100 * cls_ok / max(len(pairs), 1):.0f} %)"
    )
    ap = [p["after_pred_pos"] for p in pairs if "after_pred_pos" in p]
    apr = [p["after_pred_rot"] for p in pairs if "after_pred_rot" in p]
    af = [p["after_pos"] for p in pairs if "after_pos" in p]
    afr = [p["after_rot"] for p in pairs if "after_rot" in p]
    if ap:
        lines.append(
            f"- object after, predicted: median {1000 * statistics.median(ap):.1f} mm,"
            f" {statistics.median(apr):.2f}° (n = {len(ap)})"
        )
    if af:
        lines.append(
            f"- object after, refined by 3DTM: median {1000 * statistics.median(af):.1f} mm,"
            f" {statistics.median(afr):.2f}° (n = {len(af)})"
        )
    tj = [p["traj_err_median"] for p in pairs if "traj_err_median" in p]
    if tj:
        lines.append(
            f"- object trajectory during manipulation: median of per-subtask medians"
            f" {1000 * statistics.median(tj):.1f} mm (n = {len(tj)})"
        )
    dom = [p for p in pairs if p.get("dominant_true") and p.get("dominant_found")]
    if dom:
        ok = {d: sum(p["dominant_found"] == d for p in dom if p["dominant_true"] == d)
              for d in ("proximal", "distal")}  # fmt: skip
        n = {d: sum(p["dominant_true"] == d for p in dom) for d in ("proximal", "distal")}
        lines.append(
            f"- dominant motion (Pass 3) right: {sum(ok.values())}/{len(dom)}"
            f" (proximal {ok['proximal']}/{n['proximal']}, distal {ok['distal']}/{n['distal']})"
        )
    # repetition over matched subtasks
    tp = fp = fn = 0
    ferr, cyc_ok, cyc_n = [], 0, 0
    for p in pairs:
        rt, rf = p["repetitive_true"], p["repetitive_found"]
        if rt and rf:
            tp += 1
            best = max(rf, key=lambda iv: iv["end"] - iv["start"])
            ferr.append(abs(best["frequency_hz"] - rt["frequency_hz"]) / rt["frequency_hz"])
            true_cycles = rt["frequency_hz"] * (rt["end_time"] - rt["start_time"])
            cyc_n += 1
            cyc_ok += abs(sum(iv["cycles"] for iv in rf) - true_cycles) <= 1.0
        elif rt and not rf:
            fn += 1
        elif rf and not rt:
            fp += 1
    lines.append(
        f"- repetition: TP {tp}, FP {fp}, FN {fn}, F1 {f1(tp, tp + fp, tp + fn):.2f};"
        + (
            f" frequency error median {100 * statistics.median(ferr):.1f} %;"
            f" cycles within ±1: {cyc_ok}/{cyc_n}"
            if ferr
            else ""
        )
    )

    # breakpoint F1 at 0.2 s, ours vs PELT at each penalty
    def bp_f1(key) -> float:
        counts = [0, 0, 0]
        for r in rows:
            found = r["breakpoints_found"] if key is None else r["pelt"][key]
            counts[0] += len(match(found, r["breakpoints_true"], 0.2))
            counts[1] += len(found)
            counts[2] += len(r["breakpoints_true"])
        return f1(*counts)

    text = f"- breakpoint F1 at 0.2 s: grasptrace {bp_f1(None):.2f}"
    if rows and all(r["pelt"] is not None for r in rows):
        text += (
            "; ruptures PELT (l2 on z-scored area, speed, sweep rate), by penalty: "
            + ", ".join(f"{pen:g}: {bp_f1(str(pen)):.2f}" for pen in PELT_PENALTIES)
        )
    else:
        text += " (ruptures not installed: no peer)"
    lines.append(text)
    secs = [r["seconds"] for r in rows]
    lines.append(
        "- analysis time per recording (in memory, loading excluded): median"
        f" {statistics.median(secs):.2f} s"
    )
    return lines + [""]


def confusion(rows: list[dict]) -> list[str]:
    pairs = [p for r in rows for p in r["pairs"]]
    table = collections.Counter((p["leaf_true"], p["leaf_found"]) for p in pairs)
    leaves = sorted({p["leaf_true"] for p in pairs})
    lines = ["| true leaf | n | correct | found instead |", "|---|---|---|---|"]
    for leaf in leaves:
        n = sum(v for (a, _), v in table.items() if a == leaf)
        ok = table[(leaf, leaf)]
        other = ", ".join(
            f"{b} ×{v}" for (a, b), v in sorted(table.items()) if a == leaf and b != leaf
        )
        lines.append(f"| {leaf} | {n} | {ok} | {other} |")
    return lines + [""]


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raise TimeoutError in this (main) thread after ``seconds``."""

    def handler(signum, frame):
        raise TimeoutError(f"took longer than {seconds} s")

    previous = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def cached_evaluate(path: pathlib.Path, config: Config, tag: str) -> dict:
    """evaluate(), cached beside the recording so that an interrupted run resumes."""
    cache = path.with_name(f"{path.name}.{tag}.json")
    if cache.exists():
        return json.loads(cache.read_text())
    row = evaluate(path, config)
    cache.write_text(json.dumps(row, default=float))
    return row


def method_config(method: str) -> Config:
    """The configuration of a leaf-suite method: a ``SearchConfig.reorient`` value, with
    ``+holdN`` for the estimate over N frames of the hold (``GraspConfig.hold_frames``),
    ``+afterX`` for the after-pose term's weight X (``estimate_after_weight``; ``+after0``
    without it), ``+ascaleX`` for its scale X mm (``estimate_after_scale``), ``+priorX`` for
    the prior's width X degrees (``estimate_prior_deg``) and ``+liftX`` for the lifted-object
    test's rise X cm (``GraspConfig.lift_min``; ``+lift0`` without it), ``+retryX`` for the
    unnamed grasp's retry radius X cm (``+retry0`` without it), ``+unknown`` to keep an
    unmoved object's unnamed grasp ``unknown`` (``GraspConfig.unmoved_unknown_is_none``
    False)."""
    name, *mods = method.split("+")
    base = Config()
    search, hold, grasp = {"reorient": name}, 0, {}
    for m in mods:
        if m.startswith("hold"):
            hold = int(m[4:])
        elif m.startswith("lift"):
            grasp["lift_min"] = float(m[4:]) * 1e-2
        elif m.startswith("retry"):
            grasp["retry_unknown_radius"] = float(m[5:]) * 1e-2
        elif m == "unknown":
            grasp["unmoved_unknown_is_none"] = False
        elif m.startswith("ascale"):
            search["estimate_after_scale"] = float(m[6:]) * 1e-3
        elif m.startswith("after"):
            search["estimate_after_weight"] = float(m[5:])
        elif m.startswith("prior"):
            search["estimate_prior_deg"] = float(m[5:])
        else:
            raise SystemExit(f"unknown method modifier {m!r} in {method!r}")
    return dataclasses.replace(
        base,
        search=dataclasses.replace(base.search, **search),
        grasp=dataclasses.replace(base.grasp, hold_frames=hold, **grasp),
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=40, help="recordings in the mixed suite")
    ap.add_argument("--leaf-n", type=int, default=5, help="recordings per taxonomy leaf")
    ap.add_argument("--paper-n", type=int, default=6, help="recordings per paper 1-task")
    ap.add_argument("--seed", type=int, default=100000)
    ap.add_argument("--work", default=None, help="folder for the simulated recordings")
    ap.add_argument("--json", default=None, help="write the raw rows here")
    ap.add_argument("--screw-n", type=int, default=10, help="screw tasks at 0.3-1.5 Hz")
    ap.add_argument("--tag", default="", help="cache tag (separate caches per code version)")
    ap.add_argument("--simulate-only", action="store_true",
                    help="only simulate the suite's recordings")  # fmt: skip
    ap.add_argument("--sim-timeout", type=float, default=180.0,
                    help="skip a seed whose simulation takes longer (s)")  # fmt: skip
    ap.add_argument(
        "--leaf-margin",
        type=float,
        default=0.003,
        help="label margin of the leaf suite's grasps, m (simulator label_margin_m)",
    )
    ap.add_argument(
        "--part",
        default=None,
        help="i/n with --simulate-only: simulate every n-th recording from the i-th "
        "(run n processes to use n cores)",
    )
    ap.add_argument(
        "--bias-model",
        default="metal",
        choices=("metal", "penetrating", "penetrating-hand"),
        help="tracker error of the leaf suite (simulator bias_model)",
    )
    ap.add_argument(
        "--reorient",
        default="paper",
        help="comma-separated SearchConfig.reorient methods run on the leaf suite (a method"
        " may end in +holdN: GraspConfig.hold_frames = N)",
    )
    ap.add_argument(
        "--other-method",
        default=None,
        help="the method (as in --reorient) of every suite but the leaf suite (default: the"
        " configuration's default)",
    )
    ap.add_argument(
        "--no-margin-too",
        action="store_true",
        help="also run the leaf suite with margin 0 (grasps on thresholds)",
    )
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    work = pathlib.Path(args.work or tempfile.mkdtemp(prefix="grasptrace-acc-"))
    mixed = ["paper-cylinder", "paper-stick", "paper-screw", "ntask"]
    leaves = [s for s in SCENARIOS if s.startswith("grasp-")]
    ap_screw = args.screw_n
    plan: dict[str, list[tuple[str, int]]] = {"mixed": [], "paper-cylinder": [],
                                              "paper-stick": [], "leaves": []}  # fmt: skip
    seed = args.seed
    for i in range(args.n):
        plan["mixed"].append(
            # even places cycle through the paper's tasks and the N-task, odd ones all leaves
            (mixed[(i // 2) % len(mixed)] if i % 2 == 0 else leaves[(i // 2) % len(leaves)], seed)
        )
        seed += 1
    for name in ("paper-cylinder", "paper-stick"):
        for _ in range(args.paper_n):
            plan[name].append((name, seed))
            seed += 1
    for leaf in leaves:
        for _ in range(args.leaf_n):
            plan["leaves"].append((leaf, seed))
            seed += 1
    if args.no_margin_too:
        plan["leaves-m0"] = [(leaf, s) for leaf, s in plan["leaves"]]
    plan["screw"] = []
    for _ in range(ap_screw):
        plan["screw"].append(("paper-screw", seed))
        seed += 1
    methods = [m for m in args.reorient.split(",") if m]
    by_method: dict[str, list[dict]] = {m: [] for m in methods}
    results: dict[str, list[dict]] = {}
    results_noreo: list[dict] = []
    t_start = time.perf_counter()
    total = sum(len(v) for v in plan.values())
    done = 0
    skipped: list[str] = []
    part_i, part_n = (int(x) for x in (args.part or "0/1").split("/"))
    position = -1
    for group, items in plan.items():
        results[group] = []
        for scenario, s0 in items:
            position += 1
            if args.simulate_only and position % part_n != part_i:
                continue
            overrides = {
                "leaves": {
                    "bias_deg": (3.0, 12.0),
                    "label_margin_m": args.leaf_margin,
                    "bias_model": args.bias_model,
                },  # fmt: skip
                "leaves-m0": {"bias_deg": (3.0, 12.0)},
                "screw": {"screw_hz": (0.3, 1.5)},
            }.get(group, {})
            suffix = f"-m{args.leaf_margin * 1000:g}" if group == "leaves" else ""
            if group == "leaves" and args.bias_model != "metal":
                suffix += f"-{args.bias_model}"
            # A leaf whose grasp cannot be synthesized for a seed takes a spare seed, so that
            # every leaf has --leaf-n recordings.
            spares = [s0 + 1_000_000 * k for k in range(4 if group.startswith("leaves") else 1)]
            done_already = [work / f"{scenario}-{s}{suffix}" for s in spares]
            done_already = [c for c in done_already if (c / "recording.toml").exists()]
            path = done_already[0] if done_already else None
            for s in spares if path is None else ():
                cand = work / f"{scenario}-{s}{suffix}"
                try:
                    with time_limit(args.sim_timeout):
                        simulate(scenario, cand, seed=s, overwrite=cand.exists(), **overrides)
                    path = cand
                    break
                except (SimulationError, TimeoutError) as exc:
                    skipped.append(f"{scenario} seed {s}: {type(exc).__name__}: {str(exc)[:120]}")
            if path is None:
                continue
            if args.simulate_only:
                continue
            if group == "leaves":
                for method in methods:
                    cfg = method_config(method)
                    by_method[method].append(cached_evaluate(path, cfg, args.tag + method))
                results[group].append(by_method[methods[0]][-1])
            else:
                other = Config() if args.other_method is None else method_config(args.other_method)
                results[group].append(cached_evaluate(path, other, args.tag + "reo"))
            if group == "leaves":  # what the search buys
                no_reo = Config(grasp=GraspConfig(reorient=False))
                results_noreo.append(cached_evaluate(path, no_reo, args.tag + "noreo"))
            done += 1
            print(f"[{done}/{total}] {group}: {path.name} ({time.perf_counter() - t_start:.0f} s)",
                  file=sys.stderr)  # fmt: skip
    if args.simulate_only:
        print(f"simulated into {work}; skipped: {skipped}")
        return 0
    lines = [f"Command: `.venv/bin/python bench/bench_accuracy.py --n {args.n}"
             f" --leaf-n {args.leaf_n}"
             f" --paper-n {args.paper_n} --seed {args.seed} --leaf-margin {args.leaf_margin}"
             f" --screw-n {args.screw_n} --bias-model {args.bias_model} --reorient {args.reorient}"
             f"{' --no-margin-too' if args.no_margin_too else ''}`", ""]  # fmt: skip
    lines += summarize(results["mixed"], f"Mixed suite ({len(results['mixed'])} recordings)")
    lines += summarize(results["paper-cylinder"], "Paper 1-task #1: cylinder")
    lines += summarize(results["paper-stick"], "Paper 1-task #2: stick")
    if results.get("screw"):
        lines += summarize(results["screw"], "Screw tasks, twist strokes at 0.3–1.5 Hz")
    for method in methods:
        lines += summarize(by_method[method], f"Leaf suite, tracker bias 3–12° ({args.bias_model}"
                           f"), label margin {args.leaf_margin * 1000:g} mm, with re-orientation"
                           f" '{method}'")  # fmt: skip
        lines += confusion(by_method[method])
    lines += summarize(results_noreo, "Leaf suite, without re-orientation")
    lines += confusion(results_noreo)
    if results.get("leaves-m0"):
        lines += summarize(results["leaves-m0"], "Leaf suite with label margin 0 (grasps on "
                           "thresholds), with re-orientation")  # fmt: skip
        lines += confusion(results["leaves-m0"])
    shares = collections.defaultdict(float)
    for r in results["mixed"]:
        for k, v in r["timings"].items():
            shares[k] += v
    tot = max(sum(shares.values()), 1e-12)
    lines.append("Time shares of the passes over the mixed suite: " + ", ".join(
        f"{k} {100 * v / tot:.0f} %" for k, v in shares.items()))  # fmt: skip
    if skipped:
        lines.append("")
        lines.append(f"Seeds skipped because the simulator failed or timed out ({len(skipped)}):")
        lines += [f"- {x}" for x in skipped]
    print("\n".join(lines))
    if args.json:
        doc = {"rows": results, "noreo": results_noreo, "by_method": by_method}
        pathlib.Path(args.json).write_text(json.dumps(doc, default=float, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
