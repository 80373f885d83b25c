"""Tuning scratch for issue 16: what limits the tracker-error estimate's orientation error.

Runs ``analyze`` once per simulated recording (the configuration's default, the estimate,
with ``--capture`` settings applied) and captures, for each subtask's last look of Pass 2,
what ``recognize_grasp`` was given (the averaged measured hand, the pivot, the localized
object, the pose-after evidence, ...), the averaged glove angles, and the truth at that frame
(hand pose, glove angles). Then re-runs only ``recognize_grasp`` under variants and prints
leaf and power/precision accuracy, how often the corrected hand is nearer its true
orientation, and the median orientation error.

Variants (``;``-separated; each a name and ``key=value`` settings):

- ``base``: the captured inputs as they are;
- ``trueglove``: the measured hand rebuilt from the TRUE glove angles at the measured hand
  pose (the glove's noise and calibration error removed, the tracker's error kept);
- ``truecontacts``: only the segments the true hand touches (within 2 mm) are drawn to the
  object (the weights of the others set to 0);
- ``both``: the two together (an oracle no analysis has: what the contacts could give);
- ``noafter``: the pose after the task not used;
- settings: any ``SearchConfig.estimate_*`` field without its prefix (``prior_deg=7``).

``--decompose`` also splits each variant's remaining error (the rotation from the true hand
to the corrected one, a rotation vector in W) along the directions the true contacts
constrain: for each segment the true hand touches, the nearest object point p and its normal
n give the row (p - pivot) x n (a small rotation w about the pivot moves p along n by
w . ((p - pivot) x n)); the eigenvectors of the rows' sum of outer products order the
directions from most to least constrained. It prints the median error in the directions
whose eigenvalue is at least 1 % and at least 10 % of the largest, the median error in the
directions below 1 % (those the contacts leave nearly free: a rotation about the line from
the pivot to a ball's centre), and the quartiles of the least eigenvalue's fraction. One point
per touching segment: a phalanx lying along a stick constrains more than this counts. For
the grasps with the pose-after evidence it prints how much the object turned over the hold,
the evidence's RMS at the true correction (its noise) and its sensitivity to the correction
about the truth per direction (mm of RMS per degree).

The second look's evidence (its start) comes from the captured first look, so a variant that
changes the first look is approximated; bench/bench_accuracy.py measures the pipeline.
Development seeds only (BENCHMARKS.md names them).

    PYTHONPATH=src .venv/bin/python tools/tuning/oracle_reorient.py --root DIR --cache C.pkl \
        --capture "prior_deg=5" --variants "base;base prior_deg=7;both prior_deg=7"

(BENCHMARKS.md's tenth-session table of issue 16 was captured with ``--capture
"prior_deg=5"``, the default then.)
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import pickle
import statistics
import sys

import numpy as np
from scipy.spatial.transform import Rotation

from grasptrace import grasp as grasp_mod
from grasptrace import pipeline
from grasptrace.config import Config
from grasptrace.hand import GLOVE18_COLUMNS, segments_from_glove
from grasptrace.io import load_recording
from grasptrace.proximity import segment_surface_distances
from grasptrace.transforms import rotation_angle, transform_from_pos_quat_wxyz


def _settings(text: str) -> dict:
    """``key=value ...`` as ``SearchConfig.estimate_*`` settings."""
    return {f"estimate_{k}": float(v) for k, v in (p.split("=") for p in text.split())}


def _capture_one(bundle: pathlib.Path, config: Config) -> dict:
    calls: dict[int, dict] = {}
    real_at, real_rg = pipeline.grasp_at_frame, grasp_mod.recognize_grasp

    def spy_at(track, k, object_W, **kw):
        cfg = kw.get("config") or grasp_mod.GraspConfig()
        half = grasp_mod._average_half_window(track, cfg)
        T, _ = track.averaged_pose_at(k, half)
        idx = track._window(k, half)
        glove = None
        if track.glove_rad is not None:
            glove = track.glove_rad[idx].mean(axis=0) if idx is not None else track.glove_rad[k]
        box: dict = {}

        def spy_rg(seg, pivot, obj, **more):
            box.update(seg=seg, pivot=pivot, kw=more)
            return real_rg(seg, pivot, obj, **more)

        grasp_mod.recognize_grasp = spy_rg
        try:
            g = real_at(track, k, object_W, **kw)
        finally:
            grasp_mod.recognize_grasp = real_rg
        # the last look per grasp frame is the one the analysis keeps
        calls[k] = dict(t=float(track.t[k]), T=T, glove=glove, model=track.model,
                        object_W=object_W, rg=box)  # fmt: skip
        return g

    pipeline.grasp_at_frame = spy_at
    try:
        rec = load_recording(bundle)
        pipeline.analyze(rec, config)
    finally:
        pipeline.grasp_at_frame = real_at
    return {"bundle": str(bundle), "calls": list(calls.values()), "truth": rec.truth}


def _row_at(path: pathlib.Path, t: float) -> np.ndarray:
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return a[int(np.clip(np.searchsorted(a[:, 0], t), 0, len(a) - 1))]


def entries(captured: list[dict]):
    """One dict per captured grasp matched to a true subtask within 1 s."""
    for r in captured:
        b = pathlib.Path(r["bundle"])
        header = (b / "truth" / "glove.csv").read_text().split("\n", 1)[0].split(",")[1:]
        order = [header.index(c) for c in GLOVE18_COLUMNS]
        for c in r["calls"]:
            if "seg" not in c["rg"]:
                continue  # the hand was not at the object: no chain was run
            ts = min(r["truth"]["subtasks"], key=lambda s: abs(s["grasp_time"] - c["t"]))
            if abs(ts["grasp_time"] - c["t"]) > 1.0:
                continue
            h = _row_at(b / "truth" / "hand.csv", c["t"])
            yield {
                "bundle": b.name, "leaf": ts["grasp"], "cls": ts["grasp_class"], "c": c,
                "T_true": transform_from_pos_quat_wxyz(h[1:4], h[4:8]),
                "glove_true": np.radians(_row_at(b / "truth" / "glove.csv", c["t"])[1:][order]),
            }  # fmt: skip


TAUS = (0.01, 0.1)  # eigenvalue fractions of the largest: "constrained" directions


def measured_error(e: dict) -> np.ndarray:
    """(3, 3) the measured hand's orientation error in W (measured = error @ true)."""
    return e["c"]["T"][:3, :3] @ e["T_true"][:3, :3].T


def true_distances(e: dict) -> tuple[np.ndarray, np.ndarray]:
    """Surface distances (16, m) from the object points to the TRUE hand's segments (inf
    where undefined) and which segments touch (16,) bool: within 2 mm."""
    c = e["c"]
    true_seg = segments_from_glove(e["glove_true"][None], e["T_true"][None], c["model"])[1]
    d = segment_surface_distances(true_seg, c["object_W"].points)[0]
    d = np.where(np.isfinite(d), d, np.inf)
    return d, d.min(axis=-1) < 0.002


def contact_directions(e: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """Eigenvalues (3,) decreasing and eigenvectors (3, 3) as columns of the true contacts'
    rotation constraints about the pivot (see ``--decompose``); None without two contacts."""
    c = e["c"]
    d, touching = true_distances(e)
    if touching.sum() < 2:
        return None
    k = d[touching].argmin(axis=-1)
    p, n = c["object_W"].points[k], c["object_W"].normals[k]
    a = np.cross(p - np.asarray(c["rg"]["pivot"], dtype=float), n)
    lam, vec = np.linalg.eigh(a.T @ a)
    return lam[::-1], vec[:, ::-1]


def after_sensitivity(e: dict) -> tuple[float, float, np.ndarray] | None:
    """For a grasp with the pose-after evidence: the object's rotation over the hold as
    measured (deg), the evidence's RMS at the true correction (m), and its sensitivities
    (3,) about the truth, least first, in m of RMS per degree (the square roots of the
    eigenvalues of the RMS²'s Hessian by central differences over 1°). None without it."""
    c = e["c"]
    after = c["rg"]["kw"].get("after")
    if after is None:
        return None
    w0 = Rotation.from_matrix(measured_error(e).T).as_rotvec()  # the true correction
    pivot = np.asarray(c["rg"]["pivot"], dtype=float)
    h = np.radians(1.0)
    steps = h * np.eye(3)
    sq = [[after.rms(np.array([w0 + si + sj, w0 + si - sj, w0 - si + sj, w0 - si - sj]), pivot)
           ** 2 for sj in steps] for si in steps]  # fmt: skip
    H = np.array([[(q[0] - q[1] - q[2] + q[3]) / (4 * h * h) for q in row] for row in sq])
    lam = np.clip(np.linalg.eigvalsh(H / 2), 0.0, None)  # RMS² ≈ dwᵀ (H/2) dw near the truth
    moved = after.T_W_O_moved[:3, :3] @ after.T_W_O_grasp[:3, :3].T
    rms0 = float(after.rms(w0[None], pivot)[0])
    return float(np.degrees(rotation_angle(moved))), rms0, np.sqrt(lam) * h


def run(e: dict, variant: str, settings: dict) -> tuple:
    """(label, error before, error after, remaining error's rotation vector in W, rad) for
    one grasp under a variant (errors in degrees)."""
    c, kw = e["c"], dict(e["c"]["rg"]["kw"])
    seg = c["rg"]["seg"]
    search = kw["search"]
    if variant in ("trueglove", "both"):
        seg = segments_from_glove(e["glove_true"][None], c["T"][None], c["model"])[1]
    if variant in ("truecontacts", "both"):
        _, touching = true_distances(e)
        search = dataclasses.replace(search, weights=tuple(search.weight_array * touching))
    if variant == "noafter":
        kw["after"] = None
    if settings:
        search = dataclasses.replace(search, **settings)
    kw["search"] = search
    g = grasp_mod.recognize_grasp(seg, c["rg"]["pivot"], c["object_W"], **kw)
    E = measured_error(e)
    before = float(np.degrees(rotation_angle(E)))
    residual = g.T_W_correction[:3, :3] @ E
    after = float(np.degrees(rotation_angle(residual)))
    return g.label, before, after, Rotation.from_matrix(residual).as_rotvec()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True, help="folder of simulated recordings")
    ap.add_argument("--cache", required=True, help="pickle of the captured inputs")
    ap.add_argument("--variants", default="base;both")
    ap.add_argument("--capture", default="", help="estimate settings of the captured analysis")
    ap.add_argument(
        "--decompose",
        action="store_true",
        help="split the remaining error by what the true contacts and the pose after see",
    )
    args = ap.parse_args(argv)
    cache = pathlib.Path(args.cache)
    if cache.exists():
        captured = pickle.loads(cache.read_bytes())
    else:
        root = pathlib.Path(args.root)
        bundles = sorted(p for p in root.iterdir() if (p / "recording.toml").exists())
        base = Config()
        config = dataclasses.replace(
            base, search=dataclasses.replace(base.search, **_settings(args.capture))
        )
        captured = []
        for i, b in enumerate(bundles):
            print(f"[{i + 1}/{len(bundles)}] {b.name}", file=sys.stderr, flush=True)
            captured.append(_capture_one(b, config))
        cache.write_bytes(pickle.dumps(captured))
    es = list(entries(captured))
    print(f"{len(es)} grasps from {len(captured)} recordings")
    dirs = [contact_directions(e) if args.decompose else None for e in es]
    sens_all = [after_sensitivity(e) if args.decompose else None for e in es]
    if args.decompose:
        sens = [x for x in sens_all if x is not None]
        if sens:
            q = lambda v: " ".join(f"{x:.2f}" for x in np.percentile(v, [25, 50, 75]))  # noqa: E731
            print(f"{len(sens)} with the pose-after evidence: the object's measured rotation over "
                  f"the hold quartiles {q([x[0] for x in sens])}°; the evidence's RMS at the true "
                  f"correction {q([1e3 * x[1] for x in sens])} mm; its sensitivity about the "
                  f"truth, least / middle / most direction, mm per degree: "
                  f"{q([1e3 * x[2][0] for x in sens])} / {q([1e3 * x[2][1] for x in sens])} / "
                  f"{q([1e3 * x[2][2] for x in sens])}")  # fmt: skip
    for text in args.variants.split(";"):
        name, _, rest = text.strip().partition(" ")
        settings = _settings(rest)
        leaf = cls = closer = within = 0
        before, after, along, ratio = [], [], [], []
        outside = [[] for _ in TAUS]
        turned = []  # (the object's rotation over the hold, deg; the error after, deg)
        for i, e in enumerate(es):
            label, b, a, r = run(e, name, settings)
            if sens_all[i] is not None:
                turned.append((sens_all[i][0], a))
            if dirs[i] is not None:
                lam, vec = dirs[i]
                w = vec.T @ r  # components, most constrained first
                rel = lam / lam[0]
                for tau, out in zip(TAUS, outside, strict=True):
                    out.append(float(np.degrees(np.linalg.norm(w[rel >= tau]))))
                along.append(float(np.degrees(np.linalg.norm(w[rel < TAUS[0]]))))
                ratio.append(float(rel[2]))
            leaf += (label.id if label is not None else "none") == e["leaf"]
            cls += (label.grasp_class if label is not None else None) == e["cls"]
            closer += a < b
            within += a <= 3.0
            before.append(b)
            after.append(a)
        n = len(es)
        print(f"{text:44s} leaf {leaf}/{n}  power/precision {cls}/{n}  closer {closer}/{n}  "
              f"error median {statistics.median(before):.2f} -> {statistics.median(after):.2f}° "
              f" within 3°: {within}/{n}")  # fmt: skip
        if turned:
            mid = statistics.median(t for t, _ in turned)
            lo = [a for t, a in turned if t < mid]
            hi = [a for t, a in turned if t >= mid]
            print(f"{'':44s} with the pose-after evidence, error median where the object "
                  f"turned less / more than {mid:.1f}° over the hold: "
                  f"{statistics.median(lo):.2f}° / {statistics.median(hi):.2f}°")  # fmt: skip
        if ratio:
            parts = ", ".join(
                f"eigenvalue >= {tau:g} of the largest {statistics.median(o):.2f}°"
                for tau, o in zip(TAUS, outside, strict=True)
            )
            q = np.percentile(ratio, [25, 50, 75])
            print(f"{'':44s} {len(ratio)} with two or more true contacts: error median in the "
                  f"directions with {parts}; in those below {TAUS[0]:g}: "
                  f"{statistics.median(along):.2f}°; least/largest eigenvalue quartiles "
                  f"{q[0]:.3f} {q[1]:.3f} {q[2]:.3f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
