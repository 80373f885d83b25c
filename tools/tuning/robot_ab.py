"""Speed work on robot grasps: the same captured calls under two versions of robot.py.

    PYTHONPATH=src .venv/bin/python tools/tuning/robot_ab.py --base REV CACHE.pkl [CACHE.pkl ...]

CACHE.pkl are ``tools/tuning/robot_dev.py`` caches (the arguments robot_grasps received inside
``analyze``). The working tree's ``grasptrace.robot`` and the one at git revision REV are run
alternately on every call, ``--repeats`` times each, and the least CPU time of each is kept:
alternating in one process is the only comparison this machine's hour-to-hour speed allows.
Every field of every grasp (RobotGrasp or RobotGraspFailure) is then compared: exactly, and to
``--atol`` (a speed change that only moves rounding passes the second and not the first).
Pin it to a core (``taskset -c 0``) for figures worth writing down.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import pathlib
import pickle
import subprocess
import sys
import tempfile
import time

import numpy as np

from grasptrace import robot as new


def load_base(rev: str):
    """grasptrace.robot as it was at ``rev`` (the rest of the package is the working tree's)."""
    src = subprocess.run(["git", "show", f"{rev}:src/grasptrace/robot.py"], check=True,
                         capture_output=True, text=True).stdout  # fmt: skip
    path = pathlib.Path(tempfile.mkdtemp(prefix="robot-ab-")) / "robot_base.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("grasptrace.robot_base", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["grasptrace.robot_base"] = module
    spec.loader.exec_module(module)
    return module


def fields(grasps) -> list[dict]:
    return [{f.name: getattr(g, f.name) for f in dataclasses.fields(g)} for g in grasps]


def same(a, b, atol: float) -> bool:
    """Equal, floats and arrays to ``atol`` (atol 0: exactly)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k], atol) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y, atol) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if a is None or b is None or np.shape(a) != np.shape(b):
            return False
        return bool(np.array_equal(a, b) if atol == 0 else np.allclose(a, b, atol=atol, rtol=0))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or abs(a - b) <= atol
    return a == b


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("caches", nargs="+")
    ap.add_argument("--base", required=True, help="git revision of the robot.py to compare with")
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--atol", type=float, default=1e-9)
    args = ap.parse_args()
    base = load_base(args.base)
    rows = []
    exact = close = grasps = 0
    for cache in args.caches:
        for entry in pickle.loads(pathlib.Path(cache).read_bytes()):
            for call_args, call_kwargs in entry["calls"]:
                t_base = t_new = np.inf
                for _ in range(args.repeats):
                    t0 = time.process_time()
                    out_base = base.robot_grasps(*call_args, **call_kwargs)
                    t_base = min(t_base, time.process_time() - t0)
                    t0 = time.process_time()
                    out_new = new.robot_grasps(*call_args, **call_kwargs)
                    t_new = min(t_new, time.process_time() - t0)
                rows.append((1e3 * t_base, 1e3 * t_new, entry["path"].name))
                for a, b in zip(fields(out_base), fields(out_new), strict=True):
                    grasps += 1
                    exact += same(a, b, 0.0)
                    if not same(a, b, args.atol):
                        bad = next(k for k in a if not same(a[k], b[k], args.atol))
                        print(f"differs: {entry['path'].name} {a['gripper']} {bad}:"
                              f" {str(a[bad])[:80]} | {str(b[bad])[:80]}")  # fmt: skip
                    else:
                        close += 1
    if not rows:
        print("no calls in the caches")
        return 1
    t = np.array([(a, b) for a, b, _ in rows])
    for i, name in enumerate((args.base, "working tree")):
        c = t[:, i]
        print(f"{name}: {len(c)} calls, least of {args.repeats}: median {np.median(c):.1f},"
              f" p90 {np.percentile(c, 90):.1f}, max {c.max():.1f} ms,"
              f" over 50 ms {int((c > 50).sum())}")  # fmt: skip
    ratio = t[:, 1] / t[:, 0]
    slow = np.argsort(-t[:, 0])[:20]
    print(f"after / before: median {np.median(ratio):.3f}, on the 20 slowest calls"
          f" {np.median(ratio[slow]):.3f}")  # fmt: skip
    for tb, tn, name in sorted(rows, reverse=True)[:5]:
        print(f"  {tb:.1f} -> {tn:.1f} ms  {name}")
    print(f"grasps: {grasps}, exactly equal {exact}, equal to {args.atol:g} {close}")
    return 0 if close == grasps else 2


if __name__ == "__main__":
    raise SystemExit(main())
