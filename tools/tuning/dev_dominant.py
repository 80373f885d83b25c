"""Tuning scratch: which of the proximal and distal motions moved the object (Pass 3).

Runs the pipeline once per simulated recording (the default configuration), capturing what
:func:`grasptrace.motion.object_motion` was given (the corrected hand over the manipulation
phase) and the ObjectMotion it returned, caches that per recording, then prints, per subtask
matched to the truth (grasp times within 1 s), the true dominant motion against variants of
the rule: the paper's centre paths unsmoothed ("paper-path"), smoothed as the profiles are
("smooth", what ``grasptrace.motion`` does), and with the angle each motion turned the object
times its surface radius added ("+turn", at three smoothing windows). The simulator's truth:
"distal" for the screw tasks (the fingers turn the cap), "proximal" for everything carried.

    PYTHONPATH=src .venv/bin/python tools/tuning/dev_dominant.py --root /tmp/dom/t5700000 \
        --cache /tmp/dom/cache [--root ...]
"""

from __future__ import annotations

import argparse
import pathlib
import pickle
import sys

import numpy as np
from scipy.spatial.transform import Rotation

from grasptrace import motion as motion_mod
from grasptrace import pipeline
from grasptrace.config import Config
from grasptrace.io import load_recording
from grasptrace.profiles import savgol_window, smooth_rows


def capture(bundle: pathlib.Path, cache: pathlib.Path) -> dict:
    f = cache / f"{bundle.parent.name}-{bundle.name}.pkl"
    if f.exists():
        return pickle.loads(f.read_bytes())
    calls: list[dict] = []
    real = pipeline.object_motion

    def spy(segments, T_W_Hs, **kw):
        out = real(segments, T_W_Hs, **kw)
        calls.append({"T_W_Hs": T_W_Hs, "kw": kw, "motion": out})
        return out

    pipeline.object_motion = spy
    try:
        rec = load_recording(bundle)
        an = pipeline.analyze(rec, Config())
    finally:
        pipeline.object_motion = real
    # RMS distance of the surface (triangle centroids, area-weighted) from the frame's origin
    radii = {
        o.name: float(np.sqrt(o.mesh.area_faces @ np.sum(o.mesh.triangles_center**2, axis=1)
                              / o.mesh.area))
        for o in rec.objects
    }  # fmt: skip
    found = []
    for s in an.subtasks:
        m = s.motion
        # the last capture whose frames match this subtask's motion (a second look re-runs)
        c = next((c for c in reversed(calls) if m is not None
                  and c["motion"].frames.size == m.frames.size
                  and np.allclose(c["motion"].T_W_Os, m.T_W_Os)), None)  # fmt: skip
        found.append({"grasp_time": s.grasp_time, "object": s.object_name, "capture": c,
                      "dominant": None if m is None else m.dominant})  # fmt: skip
    row = {"truth": rec.truth["subtasks"], "found": found, "rate": rec.rate_hz, "radii": radii,
           "scenario": rec.truth["scenario"]}  # fmt: skip
    cache.mkdir(parents=True, exist_ok=True)
    f.write_bytes(pickle.dumps(row))
    return row


def _extent(T_rel, centre, window):
    """(path of ``centre``, angle turned) under the motions ``T_rel``, smoothed alike."""
    p = np.einsum("nij,j->ni", T_rel[:, :3, :3], centre) + T_rel[:, :3, 3]
    R = T_rel[:, :3, :3]
    w = Rotation.from_matrix(np.einsum("nij,nkj->nik", R[1:], R[:-1])).as_rotvec()
    turn = float(np.linalg.norm(smooth_rows(w, window, 2), axis=1).sum())
    return motion_mod.smoothed_path(p, window=window), turn


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--root", action="append", required=True)
    ap.add_argument("--cache", required=True)
    args = ap.parse_args(argv)
    rows = []
    for root in args.root:
        for b in sorted(pathlib.Path(root).iterdir()):
            if (b / "recording.toml").exists():
                print(b.name, file=sys.stderr, flush=True)
                rows.append((b.name, capture(b, pathlib.Path(args.cache))))
    variants = {  # name: (smoothing window in s, rotation counted)
        "paper-path": (0.0, False), "smooth": (0.2, False), "turn": (0.0, True),
        "smooth+turn": (0.2, True), "smooth0.1+turn": (0.1, True),
        "smooth0.4+turn": (0.4, True),
    }  # fmt: skip
    hits = dict.fromkeys(variants, 0)
    n = 0
    for name, row in rows:
        for f in row["found"]:
            tr = min(row["truth"], key=lambda t: abs(t["grasp_time"] - f["grasp_time"]))
            if abs(tr["grasp_time"] - f["grasp_time"]) > 1.0 or f["capture"] is None:
                continue
            truth = tr["motion"]["dominant"]
            c = f["capture"]
            m = c["motion"]
            T = c["T_W_Hs"][m.frames - m.frames[0] + c["kw"]["k"]]
            c_W = c["kw"]["T_W_O_k"][:3, 3]
            c_H = (np.linalg.inv(T[0]) @ np.append(c_W, 1.0))[:3]
            r = row["radii"].get(f["object"], 0.0)
            out = []
            for v, (sec, turn) in variants.items():
                w = savgol_window(row["rate"], sec, 2, 5.0) if sec else 0
                pp, pt = _extent(T @ np.linalg.inv(T[0]), c_W, w)
                dp, dt = _extent(m.D, c_H, w)
                rr = r if turn else 0.0
                dom = "proximal" if pp + rr * pt >= dp + rr * dt else "distal"
                hits[v] += dom == truth
                out.append(f"{dom[0]} {pp + rr * pt:5.2f}/{dp + rr * dt:5.2f}")
            n += 1
            print(f"{name[:44]:44s} {truth[0]} r {r * 1000:4.0f} | " + " | ".join(out))
    print(f"{n} subtasks: " + ", ".join(f"{v} {h}/{n}" for v, h in hits.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
