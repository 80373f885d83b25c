"""Tuning scratch for robot grasps (issue 18): capture Pass-2 inputs once, re-run quickly.

Run:  PYTHONPATH=src .venv/bin/python tools/tuning/robot_dev.py --work DIR --cache FILE.pkl
The first run analyzes every bundle in DIR and pickles the arguments robot_grasps received
(with the truth needed to judge them); later runs re-make the robot grasps from the pickle
with the current robot.py and print bench/bench_robot.py's summary. Tuning seeds only.
``--rows`` prints every moved subtask's outcome, ``--why`` the antipodal test's angles of every
made two-pad grasp that is not force closure (and whether each contact normal is the pad's
face normal or the object's), ``--set FIELD=VALUE`` overrides a RobotConfig field.
"""

from __future__ import annotations

import argparse
import pathlib
import pickle
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "bench"))
import bench_robot as B  # noqa: E402

from grasptrace import robot  # noqa: E402
from grasptrace.io import load_recording  # noqa: E402


def capture(work: pathlib.Path) -> list:
    out = []
    for path in sorted(p for p in work.iterdir() if (p / "recording.toml").exists()):
        calls: list = []

        def spy(*args, calls=calls, original=B._original, **kwargs):
            calls.append((args, kwargs))
            return original(*args, **kwargs)

        B.pipeline.robot_grasps = spy
        rec = load_recording(path)
        an = B.pipeline.analyze(rec)
        out.append(
            {
                "path": path,
                "subtasks": [(s.grasp_time, s.T_before, s.object_name) for s in an.subtasks],
                "calls": calls,
            }
        )
        print(path.name, len(calls), file=sys.stderr)
    return out


def why(g, config) -> str:
    """Why a two-pad grasp fails the antipodal test, in the gripper's frame."""
    R, o = g.T_object_gripper[:3, :3], g.T_object_gripper[:3, 3]
    c, n = (g.contacts_object - o) @ R, g.normals_object @ R
    d = (c[1] - c[0]) / np.linalg.norm(c[1] - c[0])
    ang = np.degrees(np.arccos(np.clip([-d @ n[0], d @ n[1]], -1, 1)))
    src = ["pad" if abs(abs(v[1]) - 1) < 1e-9 else "object" for v in n]
    return (
        f"{g.gripper[:5]} line to normals {ang[0]:.1f}° ({src[0]}), {ang[1]:.1f}° ({src[1]})"
        f" > {np.degrees(np.arctan(config.friction)):.1f}°; contacts in G"
        f" {np.round(1000 * c, 1).tolist()} mm; adjustment {g.adjustment}"
    )


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", required=True)
    ap.add_argument("--cache", required=True)
    ap.add_argument("--rows", action="store_true", help="print every moved subtask's outcome")
    ap.add_argument("--why", action="store_true",
                    help="for each made two-pad grasp that is not force closure: the angles"
                    " of the contacts' line to each contact normal, and where each normal"
                    " comes from (the pad's face or the object's)")  # fmt: skip
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a RobotConfig field (a float, or a tuple as 1,0.5,0) for"
                    " this run, for the measured and the true hand's grasps")  # fmt: skip
    args = ap.parse_args()
    overrides = {
        k: tuple(float(x) for x in v.split(",")) if "," in v else float(v)
        for k, v in (item.split("=", 1) for item in args.set)
    }
    # the true hand's grasps (bench_robot.evaluate) are made with the same overrides
    true_grasps = B.robot_grasps_from_hand
    B.robot_grasps_from_hand = lambda *a, **k: true_grasps(
        *a, **k, config=robot.RobotConfig(**overrides)
    )
    cache = pathlib.Path(args.cache)
    if not cache.exists():
        cache.write_bytes(pickle.dumps(capture(pathlib.Path(args.work))))
    data = pickle.loads(cache.read_bytes())
    results = []
    for item in data:
        # Re-make the measured grasps with the current code, then evaluate as the bench does.
        times, made = [], []
        for a, k in item["calls"]:
            t0, w0 = time.process_time(), time.perf_counter()
            made.append(robot.robot_grasps(*a, **{**k, "config": robot.RobotConfig(**overrides)}))
            times.append((time.process_time() - t0, time.perf_counter() - w0))
        if args.why:
            for g in (g for gs in made for g in gs):
                if g.made and len(g.contacts_object) == 2 and not g.force_closure:
                    print(f"{item['path'].name[6:]:52s} {why(g, robot.RobotConfig(**overrides))}")
        it = iter(made)
        subtasks = []
        for gt, T, name in item["subtasks"]:
            g = next(it) if T is not None and len(made) else ()
            subtasks.append(
                type(
                    "S",
                    (),
                    {"grasp_time": gt, "T_before": T, "object_name": name, "robot_grasps": g},
                )
            )
        fake = type("A", (), {"subtasks": subtasks})
        B.pipeline.analyze = lambda rec, fake=fake: fake
        res = B.evaluate(item["path"])
        res["times"] = times
        results.append(res)
    print("\n".join(B.summarize(results)))
    if args.rows:
        for res in results:
            for r in res["rows"]:
                if not r["moved"]:
                    continue
                for name, e in r["grippers"].items():
                    axis = e.get("axis_error_deg", float("nan"))
                    axis_o = e.get("axis_error_object_deg", float("nan"))
                    what = (f"pen {1000 * e['penetration_true_m']:.1f} mm fc {e['force_closure']}"
                            f" eps {e['epsilon']:.3f} axis W {axis:.1f} O {axis_o:.1f}"
                            f" pose rot {e.get('pose_rotation_error_deg', float('nan')):.1f}"
                            if e["made"] else f"FAIL {e['reason'][:140]}")  # fmt: skip
                    true = "true made" if e["true_made"] else f"true FAIL {e['true_reason'][:60]}"
                    print(f"{r['recording'][6:]:52s} {name[:5]} {what} | {true}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
