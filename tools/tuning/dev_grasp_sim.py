"""Development harness for Pass-2 grasp recognition on simulated recordings (issue 4).

For every recording of a suite (scenarios ``grasp-<leaf>`` of analysis.md §4 plus the paper's
cylinder and stick, tracker orientation bias 3–12°, glove noise 1–3°) it classifies the grasp

- (a) at the TRUE hand pose and glove angles (truth.json) against the true object pose, and
  against the object pose the pipeline localized (``T_before``);
- (b) at the measured pose (the pipeline's grasp frame) without re-orientation;
- (c) at the measured pose after the re-orientation search, for several search variants.

The search is evaluated by brute force: for each grasp the least surface distance of every
segment to the object is computed once for all 4,161 candidate rotations about the pivot
(cached), and each variant's choice (feasibility bound, cost segments, cost terms) is made on
that table — exactly the candidate :func:`grasptrace.search.reorient` picks for the variant
``paper`` (checked with ``--check``). Recordings are simulated on demand and cached.

Run (tuning seeds < 100000; the benchmark uses seeds >= 100000):

    .venv/bin/python tools/tuning/dev_grasp_sim.py --seeds 1-5 --root SIMS --cache CACHE
    .venv/bin/python tools/tuning/dev_grasp_sim.py --seeds 100000-100004 --root SIMS --cache CACHE

The recommended variant is also run through :func:`grasptrace.pipeline.analyze` with
``--pipeline NAME`` to confirm the end-to-end numbers.
"""

from __future__ import annotations

import argparse
import collections
import json
import pathlib
import pickle
import re
import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from grasptrace.config import Config
from grasptrace.grasp import GraspConfig, recognize_grasp
from grasptrace.hand import GLOVE18_COLUMNS, SEGMENT_WEIGHTS, HandModel, segments_from_glove
from grasptrace.io import load_recording
from grasptrace.pipeline import analyze
from grasptrace.proximity import capsule_surface_distances, palm_surface_distances
from grasptrace.rotations import candidate_set
from grasptrace.search import SearchConfig
from grasptrace.surface import OrientedPoints, oriented_points_from_mesh
from grasptrace.transforms import apply_transform, make_transform, rotate_vectors

SCENARIO_LEAVES = {
    "grasp-volar.cylindrical.type1": "volar.cylindrical.type1",
    "grasp-volar.cylindrical.type2": "volar.cylindrical.type2",
    "grasp-volar.spherical": "volar.spherical",
    "grasp-nonvolar.fingertip.prismatic.2": "nonvolar.fingertip.prismatic.2",
    "grasp-nonvolar.fingertip.prismatic.3": "nonvolar.fingertip.prismatic.3",
    "grasp-nonvolar.fingertip.prismatic.4": "nonvolar.fingertip.prismatic.4",
    "grasp-nonvolar.fingertip.prismatic.5": "nonvolar.fingertip.prismatic.5",
    "grasp-nonvolar.fingertip.circular.tripod": "nonvolar.fingertip.circular.tripod",
    "grasp-nonvolar.fingertip.circular.disc": "nonvolar.fingertip.circular.disc",
    "grasp-nonvolar.composite.prismatic_pinch": "nonvolar.composite.prismatic_pinch",
    "grasp-nonvolar.composite.lateral_pinch": "nonvolar.composite.lateral_pinch",
    "grasp-nonvolar.composite.hook": "nonvolar.composite.hook",
    "grasp-none": "none",
    "grasp-unknown": "unknown",
    "paper-cylinder": "volar.cylindrical.type2",
    "paper-stick": "nonvolar.composite.prismatic_pinch",
}
#: Least surface distances beyond this are clipped (m): exact below it (see _all_distances).
CLIP = 0.05


# ---------------------------------------------------------------------------------------------
# recordings and their cached Pass-2 inputs


#: Label margin of the simulated grasps (m); set from --margin.
def ensure_bundle(root: pathlib.Path, scenario: str, seed: int, margin: float) -> pathlib.Path:
    """The bundle ``root/<scenario>-<seed>``, simulated (bias 3–12°, label margin m) if missing."""
    out = root / f"{scenario}-{seed}"
    if not (out / "truth.json").exists():
        from grasptrace.simulate import simulate

        simulate(scenario, out, seed=seed, bias_deg=(3, 12), overwrite=out.exists(),
                 label_margin_m=margin)  # fmt: skip
    return out


def _world(model: OrientedPoints, T_W_O: np.ndarray) -> OrientedPoints:
    return OrientedPoints(
        apply_transform(T_W_O, model.points), rotate_vectors(T_W_O, model.normals), model.spacing
    )


def prepare(bundle: pathlib.Path, cache: pathlib.Path) -> list[dict]:
    """Per subtask: measured segments at the grasp frame, pivot, poses, truth (cached)."""
    f = cache / f"{bundle.name}.pkl"
    if f.exists():
        out = pickle.loads(f.read_bytes())
        if all("window" in e or not e["found"] for e in out):
            return out
    rec = load_recording(bundle)
    an = analyze(rec, Config(grasp=GraspConfig(reorient=False)))
    truth = json.loads((bundle / "truth.json").read_text())
    subject = truth["subject"]
    model = HandModel(hand_length=subject["hand_length"], hand_breadth=subject["hand_breadth"])
    meshes = {o.name: o.mesh for o in rec.objects}
    out = []
    for i, ts in enumerate(truth["subtasks"]):
        st = an.subtasks[i] if i < len(an.subtasks) else None
        g = np.radians([ts["glove_grasp_deg"][c] for c in GLOVE18_COLUMNS])[None]
        _, seg_true = segments_from_glove(g, np.asarray(ts["T_world_hand_grasp"])[None], model)
        entry = {
            "bundle": bundle.name,
            "scenario": truth["scenario"],
            "leaf": ts["grasp"],
            "grasp_class": ts["grasp_class"],
            "object": ts["object"],
            "mesh_points": oriented_points_from_mesh(meshes[ts["object"]]),
            "mesh": meshes[ts["object"]],
            "T_true": np.asarray(ts["T_world_object_before"]),
            "seg_true": seg_true,
            "touching_true": tuple(ts.get("touching_segments", ())),
            "grasp_time_true": ts["grasp_time"],
            "noise": truth["noise"],
            "found": st is not None,
        }
        if st is not None:
            k = st.grasp_frame
            entry.update(
                k=k,
                grasp_time=float(an.track.t[k]),
                seg_meas=an.track.segments_at(k),
                pivot=an.track.pivot_W[k].copy(),
                window=_window(an.track, k),
                T_est=None if st.T_before is None else np.asarray(st.T_before),
                est_object=st.object_name,
                pipeline_noreorient=st.grasp_id,
                T_W_H_meas=an.track.T_W_Hs[k].copy(),
            )
        out.append(entry)
    f.write_bytes(pickle.dumps(out))
    return out


#: Frames kept on each side of the grasp frame for the hand variants of :func:`hand_at`.
WINDOW = 60


def _window(track, k: int) -> dict:
    lo, hi = max(0, k - WINDOW), min(track.n, k + WINDOW + 1)
    return {
        "k": k - lo,
        "t": track.t[lo:hi].copy(),
        "glove": None if track.glove_rad is None else track.glove_rad[lo:hi].copy(),
        "T": track.T_W_Hs[lo:hi].copy(),
        "pivot": track.pivot_W[lo:hi].copy(),
        "valid": track.frame_valid[lo:hi].copy(),
        "model": track.model,
    }


def hand_at(entry: dict, mode: str):
    """(segments, pivot) of the measured hand at the grasp for a hand variant ``mode``.

    ``"frame"``: the grasp frame alone; ``"c<ms>"``: glove and pose averaged over the grasp
    frame ± ms; ``"f<ms>"``: both averaged over [grasp, grasp + ms]; ``"g<ms>p<ms>"``: the glove
    averaged (median) over [grasp, grasp + ms] and the pose over ± the second ms.
    """
    w = entry["window"]
    if mode == "frame":
        entry["T_W_H_avg"] = entry["T_W_H_meas"]
        return entry["seg_meas"], entry["pivot"]
    dt = float(np.median(np.diff(w["t"])))
    k, n = w["k"], len(w["t"])

    def rng(a_s: float, b_s: float) -> np.ndarray:
        lo, hi = max(0, k + int(round(a_s / dt))), min(n, k + int(round(b_s / dt)) + 1)
        idx = np.arange(lo, hi)
        return idx[w["valid"][idx]]

    if mode[0] == "c":
        ms = float(mode[1:]) / 1000
        gi = pi = rng(-ms, ms)
        stat = np.mean
    elif mode[0] == "f":
        ms = float(mode[1:]) / 1000
        gi = pi = rng(0.0, ms)
        stat = np.mean
    else:
        m = re.fullmatch(r"g(\d+)p(\d+)(m?)", mode)
        gms, pms = float(m.group(1)) / 1000, float(m.group(2)) / 1000
        gi, pi = rng(0.0, gms), rng(-pms, pms)
        stat = np.median if m.group(3) else np.mean
    T = np.eye(4)
    T[:3, :3] = Rotation.from_matrix(w["T"][pi, :3, :3]).mean().as_matrix()
    T[:3, 3] = w["T"][pi, :3, 3].mean(axis=0)
    glove = stat(w["glove"][gi], axis=0)[None]
    _, seg = segments_from_glove(glove, T[None], w["model"])
    entry["T_W_H_avg"] = T
    return seg, w["pivot"][pi].mean(axis=0)


def _use_hand(entry: dict, mode: str, root: pathlib.Path | None = None) -> None:
    """Replace the entry's measured hand by the variant ``mode`` (see :func:`hand_at`)."""
    if root is not None and "moved" not in entry:
        truth = json.loads((root / entry["bundle"] / "truth.json").read_text())
        ts = truth["subtasks"][0]
        after = ts.get("T_world_object_after")
        entry["moved"] = after is not None and bool(
            np.linalg.norm(
                np.asarray(after)[:3, 3] - np.asarray(ts["T_world_object_before"])[:3, 3]
            )
            > 0.01
        )
    if entry.get("found"):
        entry["seg_meas"], entry["pivot"] = hand_at(entry, mode)
    entry["hand"] = mode


def _all_distances(seg, pivot: np.ndarray, points: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(N, 16) least surface distance of each segment to the points for each rotation R about
    the pivot, exact up to CLIP (larger values are clipped to CLIP)."""
    a0, b0, palm0 = seg.a[0] - pivot, seg.b[0] - pivot, seg.palm[0] - pivot
    reach = max(np.linalg.norm(a0, axis=1).max(), np.linalg.norm(b0, axis=1).max(),
                np.linalg.norm(palm0, axis=1).max()) + 0.02  # fmt: skip
    # Rotations about the pivot keep distances to it: farther points are beyond CLIP.
    keep = np.linalg.norm(points - pivot, axis=1) <= reach + CLIP
    p = points[keep] - pivot
    out = np.full((len(R), 16), CLIP)
    if len(p) == 0:
        return out
    step = max(1, int(4_000_000 // (16 * len(p))))
    for s in range(0, len(R), step):
        Rc = R[s : s + step]
        a = np.einsum("nij,kj->nki", Rc, a0)
        b = np.einsum("nij,kj->nki", Rc, b0)
        pm = np.einsum("nij,kj->nki", Rc, palm0)
        dc = capsule_surface_distances(p, a, b, seg.radius).min(axis=-1)
        dp = palm_surface_distances(p, pm, seg.palm_half_thickness).min(axis=-1)
        out[s : s + step] = np.minimum(np.concatenate([dp[:, None], dc], axis=1), CLIP)
    out[:, ~seg.valid[0]] = np.inf
    return out


def distance_table(entry: dict, cache: pathlib.Path, which: str = "est") -> np.ndarray | None:
    """Cached (N, 16) distance table of the measured hand over all candidates."""
    T = entry.get("T_est") if which == "est" else entry["T_true"]
    if not entry.get("found") or T is None:
        return None
    if which == "est" and entry.get("est_object") != entry["object"]:
        return None
    f = cache / f"{entry['bundle']}-{which}-{entry.get('hand', 'frame')}.npy"
    if f.exists():
        return np.load(f)
    obj = _world(entry["mesh_points"], T)
    D = _all_distances(entry["seg_meas"], entry["pivot"], obj.points, candidate_set().R)
    np.save(f, D)
    return D


# ---------------------------------------------------------------------------------------------
# search variants on the distance table


@dataclass(frozen=True)
class Variant:
    """A Pass-2 search rule evaluated on the distance table.

    Attributes
    ----------
    max_penetration : float
        Feasible when every segment's least distance is >= -max_penetration, m.
    cost_radius : float
        Segments within this (measured pose) enter the attraction term, m.
    far_weight : float
        Weight of a repulsion term: segments beyond ``cost_radius`` in the measured pose that
        come closer in the candidate pay ``far_weight * w_s * max(far_ref - d_s, 0)`` with
        ``far_ref = min(d0_s, far_cap)`` (0 disables).
    far_cap : float
        m; see far_weight.
    contact_tolerance : float
        The contact web's tolerance, m.
    search : bool
        False: the measured pose (no re-orientation).
    """

    max_penetration: float = 0.001
    cost_radius: float = 0.02
    far_weight: float = 0.0
    far_cap: float = 0.02
    contact_tolerance: float = 0.01
    search: bool = True
    two_sided: bool = False  # attraction |d_s| instead of max(d_s, 0) (penalizes depth too)
    max_deg: float = 60.0  # largest rotation searched, degrees
    angle_weight: float = 0.0  # m per rad of rotation added to the cost (a small-error prior)
    pen_distal: float | None = None  # the distal segments' own penetration bound (soft pads)
    require_contact: bool = False  # an object that moved was touched: draw the nearest in
    cost_slack: float = 0.0  # candidates within this of the least cost count as ties, m
    keep_radius: float = 0.0  # segments within this (but not in the cost) must stay within it
    radius_plus_pen: bool = False  # the cost radius grows by the measured pose's penetration
    adapt_deg: float = 0.0  # >0: the bound rises to the least penetration within this angle
    adapt_margin: float = 0.0005  # ... plus this, m


def choose(D: np.ndarray, v: Variant, angle: np.ndarray, moved: bool = False) -> int:
    """The candidate index the variant picks (ties: smaller angle, then lower index)."""
    if not v.search:
        return 0
    w = np.asarray(SEGMENT_WEIGHTS, dtype=float)
    d0 = D[0]
    valid = np.isfinite(d0)
    radius = v.cost_radius
    if v.radius_plus_pen:
        radius += max(0.0, -float(d0[valid].min()))
    S = valid & (d0 <= radius)
    if not S.any() and v.require_contact and moved and d0[valid].min() < 0.05:
        S = valid & (d0 <= d0[valid].min() + v.cost_radius)
    if not S.any():
        return 0
    Dv = np.where(valid[None], D, 0.0)
    att = np.abs(Dv) if v.two_sided else np.maximum(Dv, 0.0)
    cost = np.sum(np.where(S[None], w * att, 0.0), axis=1)
    if v.far_weight > 0:
        F = valid & ~S
        ref = np.minimum(d0, v.far_cap)
        cost = cost + v.far_weight * np.sum(
            np.where(F[None], w * np.maximum(ref[None] - Dv, 0.0), 0.0), axis=1
        )
    if v.keep_radius > 0:
        K = valid & ~S & (d0 <= v.keep_radius)
        cost = cost + np.sum(
            np.where(K[None], w * np.maximum(Dv - v.keep_radius, 0.0), 0.0), axis=1
        )
    cost = cost + v.angle_weight * angle
    pen = np.maximum(0.0, -np.min(np.where(valid[None], D, np.inf), axis=1))
    inside = angle <= np.radians(v.max_deg) + 1e-9
    if v.adapt_deg > 0:
        small = angle <= np.radians(v.adapt_deg) + 1e-9
        least = float(pen[small].min())
        bound = v.max_penetration if least <= v.max_penetration else least + v.adapt_margin
        feasible = (pen <= bound) & inside
    elif v.pen_distal is None:
        feasible = (pen <= v.max_penetration) & inside
    else:
        bound = np.full(16, v.max_penetration)
        bound[[3, 6, 9, 12, 15]] = v.pen_distal
        feasible = np.all(np.where(valid[None], D, np.inf) >= -bound, axis=1) & inside
        pen = np.maximum(0.0, np.max(np.where(valid[None], -D - bound, -np.inf), axis=1))
    if not feasible.any():
        values, mask = pen, inside
    else:
        values, mask = cost, feasible
    idx = np.flatnonzero(mask)
    if v.cost_slack > 0 and feasible.any():
        # near-ties of the cost go to the smallest rotation
        idx = idx[values[idx] <= values[idx].min() + v.cost_slack]
        order = np.lexsort((idx, values[idx], angle[idx]))
        return int(idx[order[0]])
    order = np.lexsort((idx, angle[idx], values[idx]))
    return int(idx[order[0]])


def label_at(seg, obj: OrientedPoints, tolerance: float = 0.01):
    """The label and contact web of a hand placed as given (the pipeline's chain, no search)."""
    g = recognize_grasp(seg, np.zeros(3), obj, config=GraspConfig(tolerance, reorient=False))
    return g.label, g.web


def rotated(seg, pivot: np.ndarray, R: np.ndarray):
    return seg.transformed(make_transform(R, pivot - R @ pivot))


# ---------------------------------------------------------------------------------------------
# reports


def confusion(pairs: list[tuple[str, str]]) -> str:
    c = collections.Counter(pairs)
    lines = []
    for truth in sorted({t for t, _ in pairs}):
        row = {p: n for (t, p), n in c.items() if t == truth}
        total = sum(row.values())
        wrong = ", ".join(f"{p} x{n}" for p, n in sorted(row.items()) if p != truth)
        lines.append(f"  {truth:38s} {row.get(truth, 0):3d}/{total:<3d} {wrong}")
    return "\n".join(lines)


def score(pairs, classes) -> tuple[float, float]:
    leaf = np.mean([t == p for t, p in pairs])
    cls = np.mean([t == p for t, p in classes])
    return float(leaf), float(cls)


def _class(leaf: str) -> str | None:
    if leaf in ("none", "unknown"):
        return None
    return "power" if leaf.startswith("volar.") else "precision"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-5", help="e.g. 1-5 or 1,3,7")
    ap.add_argument("--root", required=True, type=pathlib.Path, help="simulated recordings")
    ap.add_argument("--cache", required=True, type=pathlib.Path, help="distance-table cache")
    ap.add_argument("--scenarios", default=None, help="comma-separated (default: all 16)")
    ap.add_argument("--variants", default="all")
    ap.add_argument("--details", action="store_true", help="print each misclassified grasp")
    ap.add_argument("--check", action="store_true", help="compare 'default' with search.reorient")
    ap.add_argument("--pipeline", default=None, help="run analyze() with this variant's config")
    ap.add_argument("--diagnose", default=None, help="variants (comma) to explain per grasp")
    ap.add_argument("--cached", action="store_true", help="only recordings already prepared")
    ap.add_argument("--grid", action="store_true", help="grid over the search parameters")
    ap.add_argument("--part", default=None, help="i/n: only prepare every n-th recording")
    ap.add_argument(
        "--oracle",
        action="store_true",
        help="label at the true correction rotation and explain the search's choice",
    )
    ap.add_argument("--margin", type=float, default=0.0, help="simulator label margin, m")
    ap.add_argument("--hand", default="c100", help="measured-hand variant (see hand_at)")
    args = ap.parse_args(argv)
    if "-" in args.seeds:
        lo, hi = (int(x) for x in args.seeds.split("-"))
        seeds = list(range(lo, hi + 1))
    else:
        seeds = [int(x) for x in args.seeds.split(",")]
    scenarios = args.scenarios.split(",") if args.scenarios else list(SCENARIO_LEAVES)
    root, cache = pathlib.Path(args.root), pathlib.Path(args.cache)
    root.mkdir(parents=True, exist_ok=True)
    cache.mkdir(parents=True, exist_ok=True)
    variants = VARIANTS if args.variants == "all" else {
        k: VARIANTS[k] for k in args.variants.split(",")
    }  # fmt: skip
    cands = candidate_set()
    t0 = time.perf_counter()
    entries = []
    jobs = [(sd, sc) for sd in seeds for sc in scenarios]
    if args.part:
        i, n = (int(x) for x in args.part.split("/"))
        for sd, sc in jobs[i::n]:
            try:
                for e in prepare(ensure_bundle(root, sc, sd, args.margin), cache):
                    _use_hand(e, args.hand)
                    distance_table(e, cache, "est")
                    distance_table(e, cache, "true")
            except Exception as exc:  # a scenario that cannot be simulated is reported
                print(f"skip {sc}-{sd}: {exc!r}", file=sys.stderr)
        return 0
    for sd, sc in jobs:
        if args.cached and not (cache / f"{sc}-{sd}.pkl").exists():
            continue
        if True:
            try:
                b = ensure_bundle(root, sc, sd, args.margin)
                for e in prepare(b, cache):
                    _use_hand(e, args.hand, root)
                    entries.append(e)
            except Exception as exc:  # a scenario that cannot be simulated is reported
                print(f"skip {sc}-{sd}: {exc!r}", file=sys.stderr)
    print(f"{len(entries)} grasps from {len(seeds)} seeds x {len(scenarios)} scenarios "
          f"({time.perf_counter() - t0:.0f} s to simulate/prepare)")  # fmt: skip

    results: dict[str, list] = collections.defaultdict(list)
    loc, loc_fail = [], []
    for e in entries:
        obj_true = _world(e["mesh_points"], e["T_true"])
        lab, _ = label_at(e["seg_true"], obj_true)
        results["(a) true hand, true object"].append((e, lab.id))
        if not e["found"]:
            for name in variants:
                results[name].append((e, "missed", float("nan")))
            continue
        T_est = e["T_est"]
        same = T_est is not None and e["est_object"] == e["object"]
        if same:
            obj_est = _world(e["mesh_points"], T_est)
            lab, _ = label_at(e["seg_true"], obj_est)
            results["(a') true hand, localized object"].append((e, lab.id))
            if "mesh" not in e:
                e["mesh"] = {o.name: o.mesh for o in load_recording(root / e["bundle"]).objects}[
                    e["object"]
                ]
            loc.append((e["bundle"], *localization_error(e, T_est)))
        else:
            loc_fail.append((e["bundle"], e.get("est_object"), e["object"]))
        lab, _ = label_at(e["seg_meas"], obj_true)
        results["(b') measured hand, true object, no search"].append((e, lab.id))
        D = distance_table(e, cache, "est")
        for name, v in variants.items():
            if D is None:
                results[name].append((e, "object not localized", float("nan")))
                continue
            j = choose(D, v, cands.angle, e.get("moved", False))
            seg = rotated(e["seg_meas"], e["pivot"], cands.R[j])
            lab, _ = label_at(seg, obj_est, v.contact_tolerance)
            results[name].append((e, lab.id, float(np.degrees(cands.angle[j]))))
        Dt = distance_table(e, cache, "true")
        for name in ("paper", BEST):
            v = variants.get(name) or VARIANTS[name]
            j = choose(Dt, v, cands.angle)
            seg = rotated(e["seg_meas"], e["pivot"], cands.R[j])
            lab, _ = label_at(seg, obj_true, v.contact_tolerance)
            results[f"{name} on the true object"].append((e, lab.id))
        if args.check and same:
            from grasptrace.search import reorient

            r = reorient(e["seg_meas"], e["pivot"], obj_est.points, SearchConfig())
            j = choose(D, VARIANTS["default"], cands.angle)
            if r.candidate_index != j:
                print(f"CHECK {e['bundle']}: reorient {r.candidate_index}, table {j}")

    if args.grid:
        grid(entries, cache, cands)
        return 0
    if args.oracle:
        oracle(entries, cache, root, cands, VARIANTS[BEST])
    if args.diagnose:
        diagnose(entries, cache, args.diagnose.split(","), cands)
    print(f"({time.perf_counter() - t0:.0f} s)\n")
    # A truth label is 'stable' when the true geometry gives it at 7 and 13 mm contact
    # tolerance too: a grasp on a threshold has no label noise can be expected to keep.
    stable = {}
    for e in entries:
        obj_true = _world(e["mesh_points"], e["T_true"])
        labs = {label_at(e["seg_true"], obj_true, tol)[0].id for tol in (0.007, 0.01, 0.013)}
        stable[id(e)] = labs == {e["leaf"]}
    n_st = sum(stable.values())
    print(f"stable truth labels: {n_st} of {len(entries)}")
    for e in entries:
        if not stable[id(e)]:
            print(f"    unstable: {e['bundle']}")
    for name, rows in results.items():
        srows = [r for r in rows if stable[id(r[0])]]
        if srows:
            ok = sum(r[0]["leaf"] == r[1] for r in srows)
            print(f"  on stable: {name}: leaf {100 * ok / len(srows):.1f} % (n = {len(srows)})")
    for name, rows in results.items():
        pairs = [(r[0]["leaf"], r[1]) for r in rows]
        classes = [(_class(r[0]["leaf"]), _class(r[1]) if r[1] in LEAF_SET else "x") for r in rows]
        leaf_acc, cls_acc = score(pairs, classes)
        extra = ""
        if len(rows[0]) > 2:
            ang = np.array([r[2] for r in rows])
            extra = f", median rotation {np.nanmedian(ang):.1f} deg"
        print(f"{name}: leaf {leaf_acc * 100:.1f} %, class {cls_acc * 100:.1f} % "
              f"(n = {len(rows)}{extra})")  # fmt: skip
        if name in ("(a) true hand, true object", "nosearch", "paper", BEST):
            print(confusion(pairs))
        if args.details and name in ("(a) true hand, true object", BEST):
            for r in rows:
                if r[0]["leaf"] != r[1]:
                    print(f"    {r[0]['bundle']}: {r[1]}")
    if loc:
        dp = np.array([x[1] for x in loc]) * 1000
        da = np.array([x[2] for x in loc])
        dm = np.array([x[3] for x in loc]) * 1000
        print(f"\nlocalization before the task (n = {len(loc)}, {len(loc_fail)} other object or "
              f"none): centroid error median {np.median(dp):.1f} mm, 90 % "
              f"{np.percentile(dp, 90):.1f} mm, max {dp.max():.1f} mm; orientation (mod "
              f"symmetry) median {np.median(da):.1f} deg, 90 % {np.percentile(da, 90):.1f}, max "
              f"{da.max():.1f} deg; surface RMS median {np.nanmedian(dm):.1f} mm, max "
              f"{np.nanmax(dm):.1f} mm")  # fmt: skip
        for b, p, a, m in loc:
            if p > 0.005 or a > 5 or m > 0.002:
                print(f"    {b}: centroid {p * 1000:.1f} mm, {a:.1f} deg, RMS {m * 1000:.1f} mm")
        for b, got, want in loc_fail:
            print(f"    {b}: localized {got!r}, grasped {want!r}")
    if args.pipeline:
        run_pipeline(entries, root, VARIANTS[args.pipeline])
    return 0


def localization_error(e: dict, T_est: np.ndarray) -> tuple[float, float, float]:
    """Pose error of the localized object modulo its symmetry.

    Returns
    -------
    centroid_m : float
        Distance between the estimated and true positions of the model's centroid, m.
    axis_deg : float
        Largest angle, modulo sign, between the estimated and true directions of the model's
        distinct principal axes (an axis whose second moment is within 5 % of another's is not
        distinct: a cylinder has one, a sphere none, a box three), degrees. Rotations about a
        symmetry axis and half turns are thus not errors.
    surface_m : float
        RMS distance of the estimated pose's surface points to the true pose's mesh surface, m.
    """
    pts = e["mesh_points"].points
    c = pts.mean(axis=0)
    val, vec = np.linalg.eigh(np.cov((pts - c).T))
    distinct = [
        i for i in range(3)
        if all(abs(val[i] - val[j]) > 0.05 * max(val[i], val[j]) for j in range(3) if j != i)
    ]  # fmt: skip
    T_true = e["T_true"]
    worst = 0.0
    for i in distinct:
        u, w = T_true[:3, :3] @ vec[:, i], T_est[:3, :3] @ vec[:, i]
        worst = max(worst, float(np.degrees(np.arccos(np.clip(abs(u @ w), 0.0, 1.0)))))
    mesh = e.get("mesh")
    if mesh is None:
        surface = float("nan")
    else:
        from grasptrace.proximity import point_triangle_closest

        tri = apply_transform(T_true, np.asarray(mesh.triangles).reshape(-1, 3)).reshape(-1, 3, 3)
        q = apply_transform(T_est, pts)
        d = np.concatenate([
            point_triangle_closest(q[i : i + 100, None], tri[None, :, 0], tri[None, :, 1],
                                   tri[None, :, 2])[1].min(axis=1)
            for i in range(0, len(q), 100)
        ])  # fmt: skip
        surface = float(np.sqrt(np.mean(d**2)))
    dc = np.linalg.norm(apply_transform(T_true, c) - apply_transform(T_est, c))
    return float(dc), worst, surface


def _unit_vec(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _short(name: str) -> str:
    return name.replace("_dist", "D").replace("_mid", "M").replace("_prox", "P").replace("_mc", "C")


def diagnose(entries: list[dict], cache: pathlib.Path, names: list[str], cands) -> None:
    """Per grasp whose label is wrong for one of the variants: the segments' surface distances
    (mm) at the true pose, the measured pose and each variant's choice."""
    from grasptrace.hand import SEGMENT_NAMES
    from grasptrace.proximity import segment_surface_distances

    print("distances in mm: true pose | measured | chosen by each variant (touching: *)")
    for e in entries:
        D = distance_table(e, cache, "est")
        if D is None:
            continue
        obj_true = _world(e["mesh_points"], e["T_true"])
        obj_est = _world(e["mesh_points"], e["T_est"])
        lab_t, _ = label_at(e["seg_true"], obj_true)
        rows = {"true": (segment_surface_distances(e["seg_true"], obj_true.points)[0].min(1),
                         lab_t.id, 0.0)}  # fmt: skip
        lab_m, _ = label_at(e["seg_meas"], obj_est)
        rows["measured"] = (D[0], lab_m.id, 0.0)
        wrong = False
        for name in names:
            v = VARIANTS[name]
            j = choose(D, v, cands.angle)
            lab, _ = label_at(rotated(e["seg_meas"], e["pivot"], cands.R[j]), obj_est,
                              v.contact_tolerance)  # fmt: skip
            rows[name] = (D[j], lab.id, float(np.degrees(cands.angle[j])))
            wrong |= lab.id != e["leaf"]
        if not wrong:
            continue
        print(f"-- {e['bundle']} (truth {e['leaf']})")
        print("   " + " ".join(f"{_short(n):>6s}" for n in SEGMENT_NAMES))
        for name, (d, lab, ang) in rows.items():
            cells = " ".join(f"{min(x * 1000, 99.9):5.1f}{'*' if x <= 0.01 else ' '}" for x in d)
            print(f"   {cells}  {name} {ang:.1f} deg -> {lab}")


def oracle(entries: list[dict], cache: pathlib.Path, root: pathlib.Path, cands, v) -> None:
    """Labels at the true correction (exact, and the nearest of the 4,161 candidates) on the
    localized object, and, per grasp the search gets wrong, why it preferred its choice."""
    from scipy.spatial.transform import Rotation

    rows = []
    for e in entries:
        D = distance_table(e, cache, "est")
        if D is None:
            continue
        truth = json.loads((root / e["bundle"] / "truth.json").read_text())
        T_true = np.asarray(truth["subtasks"][0]["T_world_hand_grasp"])
        R_corr = T_true[:3, :3] @ e["T_W_H_avg"][:3, :3].T
        err = Rotation.from_matrix(np.einsum("nji,jk->nik", cands.R, R_corr)).magnitude()
        j_or = int(np.argmin(err))
        obj = _world(e["mesh_points"], e["T_est"])
        lab_exact = label_at(rotated(e["seg_meas"], e["pivot"], R_corr), obj)[0].id
        lab_or = label_at(rotated(e["seg_meas"], e["pivot"], cands.R[j_or]), obj)[0].id
        j = choose(D, v, cands.angle)
        lab = label_at(rotated(e["seg_meas"], e["pivot"], cands.R[j]), obj)[0].id
        w = np.asarray(SEGMENT_WEIGHTS, dtype=float)
        d0 = D[0]
        S = np.isfinite(d0) & (d0 <= v.cost_radius)
        cost = np.sum(np.where(S[None], w * np.maximum(np.where(np.isfinite(D), D, 0), 0), 0), 1)
        pen = np.maximum(0.0, -np.min(np.where(np.isfinite(D), D, np.inf), axis=1))
        rows.append((e, lab_exact, lab_or, lab, j, j_or, cost, pen, np.degrees(err[j_or]),
                     np.degrees(Rotation.from_matrix(R_corr).magnitude())))  # fmt: skip
    n = len(rows)
    for k, name in ((1, "exact true correction"), (2, "nearest candidate"), (3, "search")):
        ok = sum(r[k] == r[0]["leaf"] for r in rows)
        print(f"oracle: {name}: leaf {100 * ok / n:.1f} % (n = {n})")
    print("grasps the search gets wrong while the nearest candidate is right:")
    for e, _, lab_or, lab, j, j_or, cost, pen, gap, mag in rows:
        if lab != e["leaf"] and lab_or == e["leaf"]:
            print(f"  {e['bundle']}: true correction {mag:.1f} deg (candidate {gap:.1f} deg off)"
                  f"; candidate cost {cost[j_or] * 1000:.1f} pen {pen[j_or] * 1000:.1f} mm; "
                  f"chosen {np.degrees(cands.angle[j]):.1f} deg cost {cost[j] * 1000:.1f} pen "
                  f"{pen[j] * 1000:.1f} mm -> {lab}")  # fmt: skip


def grid(entries: list[dict], cache: pathlib.Path, cands) -> None:
    """Leaf and class accuracy over a grid of search parameters (localized object)."""
    import itertools

    usable = [e for e in entries if distance_table(e, cache, "est") is not None]
    tables = {e["bundle"]: distance_table(e, cache, "est") for e in usable}
    objs = {e["bundle"]: _world(e["mesh_points"], e["T_est"]) for e in usable}
    print(f"grid over {len(usable)} grasps with the grasped object localized")
    memo: dict = {}
    for pen, pd, rad, mdeg, aw, rc in itertools.product(
        (0.001,), (None,), (0.01,), (15.0, 20.0, 30.0, 60.0), (0.0, 0.02, 0.05, 0.1, 0.2),
        (False, True),
    ):  # fmt: skip
        v = Variant(max_penetration=pen, cost_radius=rad, max_deg=mdeg, angle_weight=aw,
                    pen_distal=pd, require_contact=rc)  # fmt: skip
        tol = v.contact_tolerance
        ok = cls = 0
        for e in usable:
            j = choose(tables[e["bundle"]], v, cands.angle, e.get("moved", False))
            key = (e["bundle"], j, tol)
            if key not in memo:
                seg = rotated(e["seg_meas"], e["pivot"], cands.R[j])
                memo[key] = label_at(seg, objs[e["bundle"]], tol)[0].id
            got = memo[key]
            ok += got == e["leaf"]
            cls += _class(got) == _class(e["leaf"])
        n = len(usable)
        print(f"  pen {pen * 1000:.0f} mm, distal {pd}, radius {rad * 1000:.0f} mm, max "
              f"{mdeg:.0f} deg, angle weight {aw}, contact {rc}: leaf {100 * ok / n:.1f} %, "
              f"class {100 * cls / n:.1f} %")  # fmt: skip


def run_pipeline(entries: list[dict], root: pathlib.Path, v: Variant) -> None:
    """The variant through grasptrace.pipeline.analyze (confirms the table evaluation)."""
    cfg = Config(
        grasp=GraspConfig(contact_tolerance=v.contact_tolerance, reorient=v.search),
        search=SearchConfig(max_penetration=v.max_penetration, cost_radius=v.cost_radius),
    )
    pairs = []
    for b in sorted({e["bundle"] for e in entries}):
        an = analyze(load_recording(root / b), cfg)
        truth = json.loads((root / b / "truth.json").read_text())
        for i, ts in enumerate(truth["subtasks"]):
            got = an.subtasks[i].grasp_id if i < len(an.subtasks) else "missed"
            pairs.append((ts["grasp"], got))
    classes = [(_class(t), _class(p) if p in LEAF_SET else "x") for t, p in pairs]
    leaf_acc, cls_acc = score(pairs, classes)
    print(f"\npipeline.analyze with {v}: leaf {leaf_acc * 100:.1f} %, class {cls_acc * 100:.1f} %")
    print(confusion(pairs))


LEAF_SET = set(SCENARIO_LEAVES.values())
VARIANTS: dict[str, Variant] = {
    "nosearch": Variant(search=False),
    "paper": Variant(),
    # SearchConfig's defaults (--check compares this one with search.reorient)
    "default": Variant(cost_radius=0.01, adapt_deg=12.0, adapt_margin=0.0005),
    "default contact": Variant(
        cost_radius=0.01,
        adapt_deg=12.0,
        adapt_margin=0.0005,
        require_contact=True,
    ),
    "r10": Variant(cost_radius=0.01),
    "r10 pen2": Variant(cost_radius=0.01, max_penetration=0.002),
    "r10 far1": Variant(cost_radius=0.01, far_weight=1.0),
    "paper far1": Variant(far_weight=1.0),
    "r10 two-sided": Variant(cost_radius=0.01, two_sided=True),
    "r05": Variant(cost_radius=0.005),
    "r10 contact": Variant(cost_radius=0.01, require_contact=True),
    "r10 contact max20": Variant(cost_radius=0.01, require_contact=True, max_deg=20.0),
    "r10 contact aw05": Variant(cost_radius=0.01, require_contact=True, angle_weight=0.05),
    "r05 contact": Variant(cost_radius=0.005, require_contact=True),
    "r10 contact pd3": Variant(cost_radius=0.01, require_contact=True, pen_distal=0.003),
    "r10 contact pd5": Variant(cost_radius=0.01, require_contact=True, pen_distal=0.005),
    "r10 contact pen3": Variant(cost_radius=0.01, require_contact=True, max_penetration=0.003),
    "r10 contact pd3 ts": Variant(
        cost_radius=0.01, require_contact=True, pen_distal=0.003, two_sided=True
    ),
    "r10 contact pd5 ts": Variant(
        cost_radius=0.01, require_contact=True, pen_distal=0.005, two_sided=True
    ),
    "r10 contact ts": Variant(cost_radius=0.01, require_contact=True, two_sided=True),
    "r05 contact pd3 ts": Variant(
        cost_radius=0.005, require_contact=True, pen_distal=0.003, two_sided=True
    ),
    "r07 contact pd3 ts": Variant(
        cost_radius=0.007, require_contact=True, pen_distal=0.003, two_sided=True
    ),
    "r05 contact pd4 ts": Variant(
        cost_radius=0.005, require_contact=True, pen_distal=0.004, two_sided=True
    ),
    "r05 contact pd2 ts": Variant(
        cost_radius=0.005, require_contact=True, pen_distal=0.002, two_sided=True
    ),
    "r05 contact ts": Variant(cost_radius=0.005, require_contact=True, two_sided=True),
    "r05 contact pd3": Variant(cost_radius=0.005, require_contact=True, pen_distal=0.003),
    **{
        f"r{r} contact slack{k}": Variant(
            cost_radius=r / 1000, require_contact=True, cost_slack=k / 1000
        )
        for r in (5, 10)
        for k in (1, 2, 3, 5, 8)
    },
    **{
        f"r{r} contact adapt{a}m{m}": Variant(
            cost_radius=r / 1000, require_contact=True, adapt_deg=a, adapt_margin=m / 1000
        )
        for r in (5, 10)
        for a in (6, 9, 12, 15)
        for m in (0.5, 1)
    },
    **{
        f"r{r} keep{k} adapt12": Variant(
            cost_radius=r / 1000,
            require_contact=True,
            keep_radius=k / 1000,
            adapt_deg=12.0,
            adapt_margin=0.0005,
        )
        for r in (5, 7)
        for k in (10, 13)
    },
    "r7 contact adapt12": Variant(
        cost_radius=0.007, require_contact=True, adapt_deg=12.0, adapt_margin=0.0005
    ),
    **{
        name: Variant(
            cost_radius=r,
            adapt_deg=12.0,
            adapt_margin=0.0005,
            require_contact=True,
            radius_plus_pen=True,
        )
        for name, r in (("default plus", 0.01), ("r5 plus", 0.005), ("r7 plus", 0.007))
    },
    # Needs a change of search.py's cost (two-sided attraction, a small-rotation prior):
    "r10 two-sided angle0.1": Variant(cost_radius=0.01, two_sided=True, angle_weight=0.1),
}
BEST = "default contact"


if __name__ == "__main__":
    raise SystemExit(main())
