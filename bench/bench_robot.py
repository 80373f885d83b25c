"""Robot grasps (analysis.md §8, issue 18): accuracy on simulated leaf suites, and time.

Run:  taskset -c 0 .venv/bin/python bench/bench_robot.py --work DIR [--tag TAG] [--json OUT]
      (DIR holds recording bundles, e.g. simulated by
       ``bench/bench_accuracy.py --simulate-only --n 0 --paper-n 0 --screw-n 0 --leaf-n 3
       --seed 2200000 --work DIR``; without --work a small suite of --leaf-n per leaf is
       simulated from --seed)
Seeds (BENCHMARKS.md, issue 18): tuning 2300000+ (tools/tuning/robot_dev.py); development
(looked at) 2200000+, 4270000+, 4280000+, 4290000+, 4310000+; the fourth session's fresh
evaluation 4860000+. A new evaluation needs a range never simulated before.

For each recording: analyze it (the robot grasps are made in Pass 2 from the re-oriented,
measured hand and the localized object), and compute the robot grasps of the TRUE hand on the
TRUE object (truth.json's glove angles, hand and object poses; same function,
robot.robot_grasps_from_hand). Per gripper and per subtask whose object the hand moved
(truth: moved by >= 1 cm or turned by >= 5 degrees):

- made: a grasp was made (else its reason is listed);
- against the truth: the made grasp, placed in the world with the ESTIMATED object pose, is
  checked against the TRUE object (deepest penetration of its points into a pad or the palm,
  exact box distances) and the true table (z = 0): what a robot would meet;
- force closure (as computed on the estimated object) and ε;
- closing axis, ignoring its sign, two ways (BENCHMARKS.md, issue 18, says which one the
  done-when means): in the WORLD at the grasp (the made grasp's axis turned by the ESTIMATED
  object pose before the move, the true hand's by the TRUE one: the direction a robot would
  squeeze in, against where the person squeezed), and in the OBJECT frame (both axes as
  closing_axis_object: where on the object the pads press; an object localized turned by a
  near symmetry gives a large object-frame error while the world axes agree, and a pose
  error in rotation moves the world axis while the object-frame one agrees).

Time: robot_grasps per subtask (both grippers, one call), measured inside analyze, and the least
CPU time of REPEATS calls on the same inputs (the function's own cost on a noisy machine).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import pathlib
import statistics
import sys
import tempfile
import time

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")

import grasptrace.pipeline as pipeline  # noqa: E402
from grasptrace.elevation import TablePlane  # noqa: E402
from grasptrace.hand import GLOVE18_COLUMNS, HandModel  # noqa: E402
from grasptrace.io import load_recording  # noqa: E402
from grasptrace.proximity import box_surface_distances  # noqa: E402
from grasptrace.robot import (  # noqa: E402
    GRIPPERS,
    closing_axis_angle_deg,
    gripper_box_frames,
    robot_grasps_from_hand,
)
from grasptrace.simulate import SCENARIOS, SimulationError, simulate  # noqa: E402
from grasptrace.simulate.grasps import hand_segments_W  # noqa: E402
from grasptrace.surface import oriented_points_from_mesh  # noqa: E402
from grasptrace.transforms import rotation_angle  # noqa: E402

TIMES: list[tuple[float, float, float]] = []  # (CPU time, wall time, best CPU time) per call, s
_original = pipeline.robot_grasps
REPEATS = 3  # the call is made again with the same inputs; the least CPU time is also kept


def _timed(*args, **kwargs):
    # CPU time of this process is what one core spends; the wall time also counts the other
    # jobs of a shared machine. A single call's time on this machine varies by tens of per
    # cent (other jobs, caches, the interpreter's garbage collector): the least of REPEATS
    # calls on the same inputs is the function's own cost.
    c0, t0 = time.process_time(), time.perf_counter()
    out = _original(*args, **kwargs)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    best = cpu
    for _ in range(REPEATS - 1):
        c0 = time.process_time()
        _original(*args, **kwargs)
        best = min(best, time.process_time() - c0)
    TIMES.append((cpu, wall, best))
    return out


pipeline.robot_grasps = _timed

TABLE = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, np.zeros(0, bool), 0.0, np.eye(4))


def _against_truth(g, T_W_O_est, T_W_O_true, model) -> tuple[float, float]:
    """Penetration of the true object into the placed gripper (m) and its table clearance (m)."""
    R, c, h = gripper_box_frames(g)
    R_W = T_W_O_est[:3, :3] @ R
    c_W = c @ T_W_O_est[:3, :3].T + T_W_O_est[:3, 3]
    pts = model.points @ T_W_O_true[:3, :3].T + T_W_O_true[:3, 3]
    d = box_surface_distances(pts, R_W, c_W, h)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners = c_W[:, None, :] + np.einsum("kij,knj->kni", R_W, signs[None] * h[:, None, :])
    return float(max(-d.min(), 0.0)), float(corners[..., 2].min())


def evaluate(path: pathlib.Path) -> dict:
    rec = load_recording(path)
    truth = rec.truth
    n0 = len(TIMES)
    an = pipeline.analyze(rec)
    times = TIMES[n0:]
    subj = truth["subject"]
    model_hand = HandModel(side=rec.hand, hand_length=subj["hand_length"],
                           hand_breadth=subj["hand_breadth"])  # fmt: skip
    meshes = {o.name: o.mesh for o in rec.objects}
    rows = []
    for ts in truth["subtasks"]:
        T0 = np.asarray(ts["T_world_object_before"], float)
        T1 = np.asarray(ts["T_world_object_after"], float)
        moved = bool(np.linalg.norm(T1[:3, 3] - T0[:3, 3]) >= 0.01
                     or np.degrees(rotation_angle(T0[:3, :3].T @ T1[:3, :3])) >= 5.0)  # fmt: skip
        model = oriented_points_from_mesh(meshes[ts["object"]])
        glove = np.radians([ts["glove_grasp_deg"][c] for c in GLOVE18_COLUMNS])
        T_W_H = np.asarray(ts["T_world_hand_grasp"], float)
        seg = hand_segments_W(model_hand, glove, T_W_H)
        true = robot_grasps_from_hand(seg, T_W_H, ts["grasp"], model, T0, TABLE)
        # the analysed subtask nearest in grasp time
        st = min(an.subtasks, key=lambda s: abs(s.grasp_time - ts["grasp_time"]), default=None)
        if st is not None and abs(st.grasp_time - ts["grasp_time"]) > 1.0:
            st = None
        row = {"recording": path.name, "leaf": ts["grasp"], "moved": moved,
               "found": st is not None, "grippers": {}}  # fmt: skip
        for gi, name in enumerate(GRIPPERS):
            t = true[gi]
            e = {"true_made": t.made, "true_reason": None if t.made else t.reason}
            g = None
            if st is None:
                e["made"], e["reason"] = False, "no subtask found near the grasp time"
            elif st.T_before is None or st.object_name != ts["object"]:
                e["made"] = False
                e["reason"] = f"object not localized (found {st.object_name!r})"
            else:
                g = next(x for x in st.robot_grasps if x.gripper == name)
                e["made"] = g.made
                e["reason"] = None if g.made else g.reason
            if g is not None and g.made:
                pen, low = _against_truth(g, st.T_before, T0, model)
                axis_W = st.T_before[:3, :3] @ g.closing_axis_object
                e.update(
                    penetration_true_m=pen, lowest_true_m=low, force_closure=g.force_closure,
                    epsilon=g.epsilon, planned_penetration_m=g.penetration_m,
                )  # fmt: skip
                if t.made:
                    true_axis_W = T0[:3, :3] @ t.closing_axis_object
                    e["axis_error_deg"] = closing_axis_angle_deg(axis_W, true_axis_W)
                    e["axis_error_object_deg"] = closing_axis_angle_deg(
                        g.closing_axis_object, t.closing_axis_object
                    )
                    # how far the localized object is turned from the true one (a turn
                    # about a symmetry axis is not seen by the range data)
                    e["pose_rotation_error_deg"] = float(
                        np.degrees(rotation_angle(st.T_before[:3, :3].T @ T0[:3, :3]))
                    )
            if t.made:
                e["true_force_closure"] = t.force_closure
            row["grippers"][name] = e
        rows.append(row)
    return {"rows": rows, "times": times}


def pct(values, q) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def summarize(results: list[dict]) -> list[str]:
    rows = [r for res in results for r in res["rows"]]
    times = [t for res in results for t in res["times"]]
    moved = [r for r in rows if r["moved"]]
    lines = [f"{len(results)} recordings, {len(rows)} subtasks, {len(moved)} whose object the"
             " hand moved", ""]  # fmt: skip
    lines.append("| gripper | made | pen. > 1 mm (true object) | pen. > 0.05 mm / median / max |"
                 " below table (true) | force closure | ε median | axis ≤ 20° (world) |"
                 " axis error (world) median / p90 | axis ≤ 20° (object frame) |"
                 " axis error (object frame) median / p90 | true hand made |")  # fmt: skip
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
    reasons: dict[str, collections.Counter] = {}
    per_leaf: dict[str, dict[str, list]] = collections.defaultdict(
        lambda: collections.defaultdict(list)
    )
    for name in GRIPPERS:
        es = [r["grippers"][name] for r in moved]
        made = [e for e in es if e["made"]]
        pen = [e for e in made if e["penetration_true_m"] > 0.001]
        pens = [1000 * e["penetration_true_m"] for e in made]
        pen_any = sum(p > 0.05 for p in pens)  # beyond the surface samples' rounding
        low = [e for e in made if e["lowest_true_m"] < 0.0]
        fc = [e for e in made if e["force_closure"]]
        axes = [e["axis_error_deg"] for e in made if "axis_error_deg" in e]
        within = [a for a in axes if a <= 20.0]
        axes_o = [e["axis_error_object_deg"] for e in made if "axis_error_object_deg" in e]
        within_o = [a for a in axes_o if a <= 20.0]
        eps = [e["epsilon"] for e in made]
        true_made = [e for e in es if e["true_made"]]
        n = max(len(es), 1)
        m = max(len(made), 1)
        lines.append(
            f"| {name} | {len(made)}/{len(es)} ({100 * len(made) / n:.1f} %) |"
            f" {len(pen)} | {pen_any} / {statistics.median(pens) if pens else float('nan'):.1f} /"
            f" {max(pens) if pens else float('nan'):.1f} mm |"
            f" {len(low)} | {len(fc)}/{len(made)} ({100 * len(fc) / m:.1f} %) |"
            f" {statistics.median(eps) if eps else float('nan'):.3f} |"
            f" {len(within)}/{len(axes)} ({100 * len(within) / max(len(axes), 1):.1f} %) |"
            f" {statistics.median(axes) if axes else float('nan'):.1f}° /"
            f" {pct(axes, 90):.1f}° |"
            f" {len(within_o)}/{len(axes_o)} ({100 * len(within_o) / max(len(axes_o), 1):.1f} %) |"
            f" {statistics.median(axes_o) if axes_o else float('nan'):.1f}° /"
            f" {pct(axes_o, 90):.1f}° | {len(true_made)}/{len(es)} |"
        )
        reasons[name] = collections.Counter(
            (r["leaf"], e["reason"].split(":")[0][:90]) for r in moved
            for e in [r["grippers"][name]] if not e["made"]
        )  # fmt: skip
        for r in moved:
            e = r["grippers"][name]
            per_leaf[r["leaf"]][name].append(e)
    lines += ["", "Per leaf (made / moved; force closure among made; axis ≤ 20° among made"
              " with a true-hand grasp, world / object frame):", "",
              "| leaf | " + " | ".join(GRIPPERS) + " |",
              "|---|" + "---|" * len(GRIPPERS)]  # fmt: skip
    for leaf in sorted(per_leaf):
        cells = []
        for name in GRIPPERS:
            es = per_leaf[leaf][name]
            made = [e for e in es if e["made"]]
            fc = sum(e["force_closure"] for e in made)
            ax = [e["axis_error_deg"] for e in made if "axis_error_deg" in e]
            ax_o = [e["axis_error_object_deg"] for e in made if "axis_error_object_deg" in e]
            cells.append(f"{len(made)}/{len(es)}, fc {fc}, axis {sum(a <= 20 for a in ax)}/"
                         f"{len(ax)} / {sum(a <= 20 for a in ax_o)}/{len(ax_o)}")  # fmt: skip
        lines.append(f"| {leaf} | " + " | ".join(cells) + " |")
    for name in GRIPPERS:
        if reasons[name]:
            lines += ["", f"Why no {name} grasp:"]
            lines += [f"- {leaf}: {why} ({k}x)" for (leaf, why), k in reasons[name].most_common()]
    if times:
        cpu = [t[0] for t in times]
        wall = [t[1] for t in times]
        lines += ["", f"robot_grasps per subtask (both grippers), {len(times)} calls: CPU time"
                  f" median {1000 * statistics.median(cpu):.1f} ms, p90 {1000 * pct(cpu, 90):.1f}"
                  f" ms, max {1000 * max(cpu):.1f} ms; wall time median"
                  f" {1000 * statistics.median(wall):.1f} ms, p90"
                  f" {1000 * pct(wall, 90):.1f} ms"]  # fmt: skip
        best = [t[2] for t in times if len(t) > 2]
        if best:
            lines += [f"the least CPU time of {REPEATS} calls on the same inputs: median"
                      f" {1000 * statistics.median(best):.1f} ms, p90 {1000 * pct(best, 90):.1f}"
                      f" ms, max {1000 * max(best):.1f} ms, over 50 ms:"
                      f" {sum(b > 0.05 for b in best)} of {len(best)}"]  # fmt: skip
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=None, help="folder of recording bundles")
    ap.add_argument("--seed", type=int, default=2200000)
    ap.add_argument("--leaf-n", type=int, default=1, help="recordings per leaf when simulating")
    ap.add_argument("--tag", default="robot", help="cache tag (separate caches per code)")
    ap.add_argument("--json", default=None, help="write the raw rows here")
    args = ap.parse_args(argv)
    work = pathlib.Path(args.work or tempfile.mkdtemp(prefix="grasptrace-robot-"))
    if args.work is None:
        seed = args.seed
        for leaf in [s for s in SCENARIOS if s.startswith("grasp-")]:
            for _ in range(args.leaf_n):
                try:
                    simulate(leaf, work / f"{leaf}-{seed}", seed=seed, bias_deg=(3.0, 12.0),
                             label_margin_m=0.003)  # fmt: skip
                except SimulationError as exc:
                    print(f"skipped {leaf} seed {seed}: {exc}", file=sys.stderr)
                seed += 1
    paths = sorted(p for p in work.iterdir() if (p / "recording.toml").exists())
    results = []
    t0 = time.perf_counter()
    for i, path in enumerate(paths):
        cache = path.with_name(f"{path.name}.{args.tag}.json")
        if cache.exists():
            res = json.loads(cache.read_text())
        else:
            res = evaluate(path)
            cache.write_text(json.dumps(res, default=float))
        results.append(res)
        print(f"[{i + 1}/{len(paths)}] {path.name} ({time.perf_counter() - t0:.0f} s)",
              file=sys.stderr)  # fmt: skip
    print(f"Command: `bench/bench_robot.py --work {work} --tag {args.tag}`")
    print("\n".join(summarize(results)))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(results, default=float, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
