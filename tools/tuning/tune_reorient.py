"""Tuning scratch for issue 16: Pass-2 re-orientation variants on cached grasp inputs.

Runs the pipeline once per recording (``reorient = "paper"``), capturing what Pass 2 was given
at each grasp (averaged measured segments, pivot, localized object points with normals, the
touched flag) and the true hand rotation at that frame; then re-runs only Pass 2 (the method,
the contact web, virtual fingers, taxonomy, the pipeline's 2 cm retry of unnamed held grasps)
for each variant and prints leaf and power/precision accuracy, and the orientation error
against the truth before and after the correction. Tuning seeds only (2800000+ for issue 16).

    PYTHONPATH=src .venv/bin/python tools/tuning/tune_reorient.py --root /tmp/issue16/tune \
        --variants "paper;estimate;estimate prior_deg=4" [--terms]

``--terms`` decomposes the estimate's energy at the estimate and at the true correction.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import pickle
import statistics
import sys
import time

import numpy as np

from grasptrace import grasp as grasp_mod
from grasptrace import pipeline
from grasptrace.config import Config
from grasptrace.grasp import GraspConfig, hold_hands, recognize_grasp
from grasptrace.io import load_recording
from grasptrace.transforms import transform_from_pos_quat_wxyz


def capture(bundle: pathlib.Path, cache: pathlib.Path) -> list[dict]:
    f = cache / f"{bundle.name}.pkl"
    if f.exists():
        return pickle.loads(f.read_bytes())
    calls: list[dict] = []
    real_reorient, real_web = grasp_mod.reorient, grasp_mod.contact_web

    def spy_reorient(seg, pivot, pts, config, touched=False, **more):
        calls.append({"seg": seg, "pivot": pivot, "points": pts, "touched": touched})
        return real_reorient(seg, pivot, pts, config, touched, **more)

    def spy_web(seg, obj, tol):
        if calls and "obj" not in calls[-1]:
            calls[-1]["obj"] = obj
        return real_web(seg, obj, tol)

    grasp_mod.reorient, grasp_mod.contact_web = spy_reorient, spy_web
    try:
        rec = load_recording(bundle)
        an = pipeline.analyze(rec, Config())
    finally:
        grasp_mod.reorient, grasp_mod.contact_web = real_reorient, real_web
    truth = rec.truth
    ref = np.loadtxt(bundle / "truth" / "hand.csv", delimiter=",", skiprows=1, ndmin=2)
    true_st = truth["subtasks"]
    out = []
    # the first call per grasp (retries at 2 cm are re-done by the harness)
    firsts = [c for c in calls if "obj" in c]
    gi = 0
    for st in an.subtasks:
        if st.grasp is None or st.grasp.reorientation is None:
            continue
        if gi >= len(firsts):
            break
        c = firsts[gi]
        gi += 1
        j = int(np.argmin([abs(s["grasp_time"] - st.grasp_time) for s in true_st]))
        if abs(true_st[j]["grasp_time"] - st.grasp_time) > 1.0:
            continue
        k = st.grasp_frame
        end = None
        if st.release_time is not None:
            end = int(np.searchsorted(an.track.t, st.release_time))
        extra = {f"hold{nh}": hold_hands(an.track, k, end, GraspConfig(hold_frames=nh))
                 for nh in (2, 4)}  # fmt: skip
        t = float(an.track.t[k])
        i = int(np.clip(np.searchsorted(ref[:, 0], t), 0, len(ref) - 1))
        R_true = transform_from_pos_quat_wxyz(ref[i, 1:4], ref[i, 4:8])[:3, :3]
        out.append(
            {
                **c,
                "bundle": bundle.name,
                "leaf": true_st[j]["grasp"],
                "cls": true_st[j]["grasp_class"],
                "E": an.track.T_W_Hs[k][:3, :3] @ R_true.T,
                "pipeline_leaf": st.grasp_id,
                "object_ok": st.object_name == true_st[j]["object"],
                **extra,
            }
        )  # noqa: E501
    f.write_bytes(pickle.dumps(out))
    return out


def hold_of(e: dict, opts: dict):
    """The hold frames a variant asks for (``hold=N``), from the captured ones."""
    return e.get(f"hold{int(opts['hold'])}") if opts.get("hold") else None


def angle(R):
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def run(e: dict, config: Config, opts: dict | None = None):
    t0 = time.process_time()
    hold = hold_of(e, opts or {}) if e["touched"] else None
    # ``lift``: the lifted-object test with the truth as the proxy for "lifted" (every leaf
    # suite task but the pushes, ``unknown``, carries its object; the pipeline decides from the
    # sensor's rise, GraspConfig.lift_min)
    up = np.array([0.0, 0.0, 1.0]) if (opts or {}).get("lift") and e["leaf"] != "unknown" else None
    g = recognize_grasp(
        e["seg"], e["pivot"], e["obj"], touched=e["touched"], config=config.grasp,
        search=config.search, fingers=config.fingers, taxonomy=config.taxonomy, hold=hold,
        lifted_up_W=up,
    )  # fmt: skip
    dt = time.process_time() - t0
    C = g.T_W_correction[:3, :3]
    return g.label, angle(e["E"]), angle(C @ e["E"]), dt, g.reorientation


def energy_terms(entries: list[dict], config: Config) -> None:
    """Which term of the estimate's energy stands against the truth (issue 16, third round).

    For every touched grasp: the contact, penetration and prior terms at the estimate and at
    the true correction (the inverse of the tracker's error), and how often each term is
    larger at the truth; printed for the grasps left more than 3° off.
    """
    from scipy.spatial.transform import Rotation

    from grasptrace import correction

    cc, w = config.search.correction, config.search.weight_array
    c = cc.contact_radius
    rows = []
    for e in entries:
        if not e["touched"]:
            continue
        reo = correction.estimate_correction(
            e["seg"], e["pivot"], e["points"], config=cc, weights=w, touched=True
        )
        W = np.stack([Rotation.from_matrix(reo.R).as_rotvec(),
                      Rotation.from_matrix(e["E"].T).as_rotvec()])  # fmt: skip
        geo = correction._Geometry(e["seg"], e["pivot"], e["points"])
        D = geo.distances(W, geo.pools(W, c), c)
        Df = np.where(np.isfinite(D), D, c)
        con = np.sum(w * (np.clip(Df, 0, c) / c) ** 2, axis=1)
        pen = np.sum((np.maximum(-Df, 0) / cc.penetration_scale) ** 2, axis=1)
        pr = correction._prior(W, cc)
        rows.append((angle(reo.R @ e["E"]), *(con[1] - con[0], pen[1] - pen[0], pr[1] - pr[0]),
                     (con + pen + pr)[1] - (con + pen + pr)[0], reo.angle_deg,
                     np.degrees(np.linalg.norm(W[1]))))  # fmt: skip
    R = np.array(rows)
    big = R[:, 0] > 3.0
    print(f"{len(R)} touched grasps, {int(big.sum())} left > 3 deg off; energy at the truth "
          f"minus at the estimate < 0 in {int(np.sum(R[:, 4] < 0))}")  # fmt: skip
    for i, name in ((1, "contact"), (2, "penetration"), (3, "prior")):
        print(f"  {name:12s} larger at the truth in {int(np.sum(R[big, i] > 0))}/{int(big.sum())}"
              f" (median difference {np.median(R[big, i]):+.2f})")  # fmt: skip
    print(
        f"  estimate shorter than the true correction in {int(np.sum(R[:, 5] < R[:, 6]))}/"
        f"{len(R)}, median ratio {np.median(R[:, 5] / R[:, 6]):.2f}"
    )


def parse_variant(text: str) -> tuple[Config, dict]:
    parts = text.split()
    kw = {"reorient": parts[0]}
    opts = {}
    from grasptrace.hand import SEGMENT_NAMES, SEGMENT_WEIGHTS

    tax = Config().taxonomy
    for p in parts[1:]:
        k, v = p.split("=")
        if k in ("hold", "lift"):
            opts[k] = v
            continue
        if k == "tie":
            tax = dataclasses.replace(tax, shape_tie_margin=float(v))
            continue
        if k == "w_nondistal":  # scale of the non-distal segments' weights
            kw["weights"] = tuple(
                w if n.endswith("_dist") else w * float(v)
                for n, w in zip(SEGMENT_NAMES, SEGMENT_WEIGHTS, strict=True)
            )
            continue
        kw[k if k in ("cost_radius",) else f"estimate_{k}"] = float(v)
    return Config(search=dataclasses.replace(Config().search, **kw), taxonomy=tax), opts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--variants", default="paper;estimate")
    ap.add_argument("--details", action="store_true")
    ap.add_argument("--terms", action="store_true", help="the energy's terms, estimate vs truth")
    args = ap.parse_args(argv)
    root = pathlib.Path(args.root)
    cache = pathlib.Path(args.cache or root.with_name(root.name + "-cache"))
    cache.mkdir(exist_ok=True)
    bundles = sorted(p for p in root.iterdir() if (p / "recording.toml").exists())
    entries = [e for b in bundles for e in capture(b, cache)]
    print(f"{len(entries)} grasps from {len(bundles)} recordings", file=sys.stderr)
    for text in args.variants.split(";"):
        cfg, opts = parse_variant(text)
        ok = cls = closer = 0
        before, after, times = [], [], []
        wrong = []
        for e in entries:
            label, b, a, dt, reo = run(e, cfg, opts)
            ok += label.id == e["leaf"]
            cls += label.grasp_class == e["cls"]
            closer += a < b
            before.append(b)
            after.append(a)
            times.append(dt)
            if label.id != e["leaf"]:
                wrong.append(
                    f"  {e['bundle']}: {e['leaf']} -> {label.id} (err {b:.1f} -> {a:.1f}°, "
                    f"angle {reo.angle_deg:.1f}°, pen {reo.penetration_before * 1000:.1f} -> "
                    f"{reo.penetration_after * 1000:.1f} mm)"
                )
        n = len(entries)
        print(
            f"{text:50s} leaf {ok}/{n} {100 * ok / n:.1f} %  class {100 * cls / n:.1f} %  closer "
            f"{100 * closer / n:.0f} %  err median {statistics.median(before):.2f} -> "
            f"{statistics.median(after):.2f}°  CPU median {1000 * statistics.median(times):.0f} ms,"
            f" max {1000 * max(times):.0f} ms"
        )
        if args.details:
            print("\n".join(wrong))
        if args.terms and cfg.search.reorient == "estimate":
            energy_terms(entries, cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
