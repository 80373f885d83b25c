"""Tuning scratch: the object's pose before the task (Pass 1) against the simulator's truth.

For every bundle in the folders given, localizes each true subtask's object as the pipeline
does (segmentation, table scene, ``locate_before``) under one or more RegistrationConfig
variants and prints, per variant, the ADD-S error (mean distance from the true surface to the
localized one: blind to the object's symmetries) by object kind. Tuning seeds only.

    PYTHONPATH=src .venv/bin/python tools/tuning/dev_localization.py DIR [DIR ...] \\
        --set "tangential_weight=0" --set "tangential_weight=0.1"
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import statistics

import numpy as np
from trimesh.triangles import closest_point

from grasptrace.config import Config
from grasptrace.io import load_recording
from grasptrace.localization import locate_before, table_scene
from grasptrace.pipeline import compute_profiles, hand_track, segment


def add_s(mesh, T_est: np.ndarray, T_true: np.ndarray, n: int = 500) -> float:
    """Mean distance (m) from points on the true surface to the localized surface (exact)."""
    pts = np.asarray(mesh.sample(n))
    a = pts @ T_true[:3, :3].T + T_true[:3, 3]
    local = (a - T_est[:3, 3]) @ T_est[:3, :3]  # into the localized object's frame
    tri = np.asarray(mesh.triangles)
    best = np.full(len(local), np.inf)
    for k in range(0, len(tri), 256):  # every point against every triangle, in chunks
        t = tri[k : k + 256]
        q = np.repeat(local, len(t), axis=0)
        c = closest_point(np.tile(t, (len(local), 1, 1)), q)
        d = np.linalg.norm(c - q, axis=1).reshape(len(local), len(t)).min(axis=1)
        best = np.minimum(best, d)
    return float(np.mean(best))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE[,FIELD=VALUE]")
    ap.add_argument("--rows", action="store_true")
    args = ap.parse_args()
    variants = args.set or [""]
    bundles = sorted(p for d in args.dirs for p in pathlib.Path(d).iterdir()
                     if (p / "recording.toml").exists())  # fmt: skip
    res = {v: {} for v in variants}
    for path in bundles:
        truth = json.loads((path / "truth.json").read_text())["subtasks"]
        rec = load_recording(path)
        cfg0 = Config()
        track = hand_track(rec)
        prof = compute_profiles(
            track.t, track.tips_W, track.origin_W if track.global_motion else None, cfg0.profiles
        )
        seg = segment(prof, cfg0.segmentation)
        if not seg.n:
            continue
        scene = table_scene(rec, seg.n, config=cfg0.localization)
        kind = path.name.split("-")[1]
        for v in variants:
            kw = {k: float(x) for k, x in (item.split("=") for item in v.split(",") if item)}
            reg = dataclasses.replace(cfg0.registration, **kw)
            st = seg.subtasks[0]
            tr = min(truth, key=lambda s: abs(s["grasp_time"] - st.grasp_time))
            if abs(tr["grasp_time"] - st.grasp_time) > 1.0:
                continue
            loc, _ = locate_before(st, track, rec, scene, config=cfg0.localization,
                                   registration=reg)  # fmt: skip
            if loc is None or loc.name != tr["object"]:
                continue
            mesh = next(o.mesh for o in rec.objects if o.name == loc.name)
            e = add_s(mesh, loc.T_W_O, np.array(tr["T_world_object_before"]))
            res[v].setdefault(kind, []).append((e, path.name))
            if args.rows:
                print(f"{v:28s} {path.name:60s} {e * 1000:6.2f} mm")
    for v in variants:
        allv = [e for k in res[v].values() for e, _ in k]
        print(
            f"\n{v or 'defaults'}: {len(allv)} localized, ADD-S median "
            f"{1000 * statistics.median(allv):.2f} mm, p90 {1000 * np.percentile(allv, 90):.2f}"
            f", max {1000 * max(allv):.2f} mm, > 1 mm {sum(e > 0.001 for e in allv)}"
        )
        for k, rows in sorted(res[v].items()):
            es = [e for e, _ in rows]
            print(
                f"  {k:40s} median {1000 * statistics.median(es):5.2f}  max "
                f"{1000 * max(es):6.2f} mm  (n={len(es)})"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
