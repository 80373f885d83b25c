"""Benchmark of the Pass-2 re-orientation search (4,161 candidates, 1,000 object points).

A right hand (default size) in a power grasp around a cylinder of radius 3 cm (1,000 surface
points: 40 around x 25 along 12 cm), the hand then perturbed by 8 degrees about a fixed axis
through the wrist (the pivot). Times the search (median of repeated runs, one core) and the
plain-loop reference on the same input (same process, same run), checks they agree, and
measures the search's peak memory with tracemalloc (numpy allocations are traced) and as the
growth of the peak resident set over a first search in a fresh process (Linux: VmHWM after
resetting it through /proc/self/clear_refs; includes the k-d tree and candidate caches).
Times are wall clock (perf_counter) and CPU (process_time).

Also times ``reorient = "estimate"`` (:mod:`grasptrace.correction`) on the same scene,
alternating with the search in the same process, and prints how far each leaves the hand
from its true orientation (the 8° perturbation); then the estimate with the pose after the
task as evidence (the grasp carried and turned, the error held in the tracker's frame). With
``--captured DIR`` (the grasp inputs ``tools/tuning/tune_reorient.py`` caches: measured hand,
pivot, localized object at real simulated grasps) both methods are timed on every grasp there
(Pass 2 for one grasp, one run each). With ``--recordings DIR`` (simulated recordings): the
CPU time of Pass 2 per grasp inside ``analyze`` with ``reorient = "estimate"``, both looks.

Run: .venv/bin/python bench/bench_search.py [--repeats N] [--captured DIR] [--recordings DIR]
(one core: taskset -c 0 ...)
"""

import os

os.environ["OMP_NUM_THREADS"] = "1"
os.environ["OPENBLAS_NUM_THREADS"] = "1"
os.environ["MKL_NUM_THREADS"] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import glob  # noqa: E402
import pickle  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from grasptrace import hand  # noqa: E402
from grasptrace.correction import AfterEvidence  # noqa: E402
from grasptrace.rotations import axis_angle_matrices  # noqa: E402
from grasptrace.search import SearchConfig, reorient, reorient_brute_force  # noqa: E402
from grasptrace.transforms import make_transform  # noqa: E402

GRASP = dict(thumb_rotate=70, thumb_mcp=25, thumb_ip=25, thumb_abduction=25,
             index_mcp=50, index_pip=70, middle_mcp=50, middle_pip=70,
             ring_mcp=50, ring_pip=70, little_mcp=50, little_pip=70)  # fmt: skip


def scene():
    glove = np.deg2rad([GRASP.get(c, 0.0) for c in hand.GLOVE18_COLUMNS])
    segs = hand.segments_from_glove(glove[None], np.eye(4)[None])[1]
    # Cylinder axis along y of H, placed (by a bisection done once) so that it just touches.
    th = np.arange(40) * 2 * np.pi / 40
    T, Y = np.meshgrid(th, np.linspace(-0.06, 0.06, 25))
    P = np.c_[0.14 + 0.03 * np.cos(T).ravel(), Y.ravel(), -0.0802 + 0.03 * np.sin(T).ravel()]
    pivot = np.zeros(3)  # the wrist
    axis = np.array([0.3, 0.8, -0.5])
    R = axis_angle_matrices(axis / np.linalg.norm(axis), np.deg2rad(8.0))
    return segs.transformed(make_transform(R, pivot - R @ pivot)), pivot, P, R


def after_scene(P, pivot, R_err):
    """AfterEvidence for :func:`scene`'s cylinder (its frame W at the grasp): the true hand
    carried 20 cm and turned 30° about z between grasp and release, the error ``R_err`` held
    in the tracker's frame about the sensor (the pivot), the pose after exact."""
    th = np.arctan2(P[:, 2] + 0.0802, P[:, 0] - 0.14)
    N = np.c_[np.cos(th), np.zeros(len(P)), np.sin(th)]
    R_turn = Rotation.from_rotvec(np.radians(30.0) * np.array([0.0, 0.0, 1.0])).as_matrix()
    shift = np.array([0.15, 0.1, 0.05])
    H_k, H_r = make_transform(np.eye(3), pivot), make_transform(R_turn, pivot + shift)
    M_k, M_r = make_transform(R_err, pivot), make_transform(R_err @ R_turn, pivot + shift)
    return AfterEvidence(
        T_W_O_grasp=np.eye(4), T_W_O_moved=M_r @ np.linalg.inv(M_k),
        pivot_release_W=pivot + shift, T_W_O_after=H_r @ np.linalg.inv(H_k),
        points_O=P, normals_O=N,
    )  # fmt: skip


def pipeline_pass2(folder):
    """CPU time of Pass 2 per subtask in ``analyze`` (reorient = "estimate"): the first look
    and, where 3DTM found the pose after the task and a tracker error explains it, the second
    (``pipeline._regrasp``); over every grasp, and by the number of looks."""
    import collections
    import pathlib

    from grasptrace import pipeline
    from grasptrace.config import Config
    from grasptrace.io import load_recording

    per = collections.defaultdict(float)
    looks = collections.Counter()
    inner = pipeline.grasp_at_frame

    def timed(*a, **k):
        c = time.process_time()
        out = inner(*a, **k)
        per[(current, k["subject"])] += time.process_time() - c
        looks[(current, k["subject"])] += 1
        return out

    pipeline.grasp_at_frame = timed
    base = Config()
    cfg = dataclasses.replace(base, search=dataclasses.replace(base.search, reorient="estimate"))
    paths = sorted(p for p in pathlib.Path(folder).iterdir() if (p / "recording.toml").is_file())
    for current in paths:
        pipeline.analyze(load_recording(current), cfg)
    pipeline.grasp_at_frame = inner
    slow = sorted(per.items(), key=lambda kv: -kv[1])[:5]
    print("slowest: " + ", ".join(f"{k[0].name} {k[1]} {1000 * v:.0f} ms ({looks[k]} look(s))"
                                  for k, v in slow))  # fmt: skip
    cs = np.array(list(per.values())) * 1000
    if cs.size:
        print(f"Pass 2 per grasp in the pipeline, 'estimate', every grasp ({cs.size} of"
              f" {len(paths)} recordings): CPU median {np.median(cs):.1f} ms, p90"
              f" {np.percentile(cs, 90):.1f} ms, max {cs.max():.1f} ms")  # fmt: skip
    for n in (1, 2):
        cs = np.array([v for key, v in per.items() if looks[key] == n]) * 1000
        if cs.size:
            print(f"Pass 2 per grasp in the pipeline, 'estimate', {n} look(s), {cs.size} grasps"
                  f" of {len(paths)} recordings: CPU median {np.median(cs):.1f} ms, p90"
                  f" {np.percentile(cs, 90):.1f} ms, max {cs.max():.1f} ms")  # fmt: skip


def _status_kb(key):
    """A Vm* field (VmRSS, VmHWM, ...) of /proc/self/status in kB (None where unavailable)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


_CHILD = """
import os, sys
sys.path.insert(0, {here!r})
from bench_search import _status_kb, scene
from grasptrace.search import reorient
segs, pivot, P, _ = scene()
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # resets VmHWM (peak RSS) to the current RSS
before = _status_kb("VmRSS")
reorient(segs, pivot, P)
print((_status_kb("VmHWM") - before) / 1e3)
"""


def _rss_peak_delta_mb():
    """Growth of the peak resident set (MB) over one first search in a fresh process."""
    code = _CHILD.format(here=os.path.dirname(os.path.abspath(__file__)))
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, env=os.environ)  # fmt: skip
        return float(out.stdout.strip().splitlines()[-1])
    except (OSError, ValueError, IndexError, subprocess.CalledProcessError):
        return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument(
        "--captured", default=None, help="folder of tools/tuning/tune_reorient.py pickles"
    )
    ap.add_argument(
        "--recordings", default=None,
        help="folder of recordings: CPU per grasp of Pass 2 in the pipeline, both looks",
    )  # fmt: skip
    args = ap.parse_args()
    if args.recordings:
        pipeline_pass2(args.recordings)
        return
    segs, pivot, P, R_err = scene()
    reorient(segs, pivot, P)  # warm-up (imports, candidate cache)
    times, cpu = [], []
    for _ in range(args.repeats):
        t, c = time.perf_counter(), time.process_time()
        fast = reorient(segs, pivot, P)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    t = time.perf_counter()
    ref = reorient_brute_force(segs, pivot, P)
    t_ref = time.perf_counter() - t
    same = (
        fast.candidate_index == ref.candidate_index
        and fast.n_feasible == ref.n_feasible
        and np.array_equal(fast.distance_after, ref.distance_after)
        and fast.cost_after == ref.cost_after
    )
    rss = _rss_peak_delta_mb()
    tracemalloc.start()
    reorient(segs, pivot, P)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    med = float(np.median(times))
    print(f"object points: {P.shape[0]}, candidates: 4161")
    print(f"chosen candidate {fast.candidate_index}: {fast.angle_deg:.2f} deg, "
          f"feasible {fast.feasible}, n_feasible {fast.n_feasible}")  # fmt: skip
    pen = (fast.penetration_before * 1e3, fast.penetration_after * 1e3)
    print(f"cost {fast.cost_before:.4f} -> {fast.cost_after:.4f} m, "
          f"penetration {pen[0]:.2f} -> {pen[1]:.2f} mm")  # fmt: skip
    print(f"segment-candidate pairs evaluated exactly: {fast.n_evaluated} of {4161 * 16}")
    print(f"search: median {med * 1000:.1f} ms wall over {len(times)} runs "
          f"(min {min(times) * 1000:.1f}, max {max(times) * 1000:.1f}); "
          f"CPU median {np.median(cpu) * 1000:.1f} ms")  # fmt: skip
    print(f"plain loop reference: {t_ref * 1000:.0f} ms (1 run, same process); "
          f"ratio {t_ref / med:.1f}x")  # fmt: skip
    print(f"same result as the reference: {same}")
    print(f"peak memory of one search (tracemalloc): {peak / 1e6:.1f} MB")
    print("peak RSS growth of a first search in a fresh process: "
          + ("n/a" if rss is None else f"{rss:.1f} MB"))  # fmt: skip
    est_cfg = dataclasses.replace(SearchConfig(), reorient="estimate")
    reorient(segs, pivot, P, est_cfg)  # warm-up
    t_paper, t_est, c_paper, c_est = [], [], [], []
    for _ in range(args.repeats):  # alternating, same process
        t, c = time.perf_counter(), time.process_time()
        paper = reorient(segs, pivot, P)
        t_paper.append(time.perf_counter() - t)
        c_paper.append(time.process_time() - c)
        t, c = time.perf_counter(), time.process_time()
        est = reorient(segs, pivot, P, est_cfg)
        t_est.append(time.perf_counter() - t)
        c_est.append(time.process_time() - c)

    def residual(R):
        return np.degrees(Rotation.from_matrix(R @ R_err).magnitude())

    print(f"reorient='estimate': median {np.median(t_est) * 1000:.1f} ms wall, CPU"
          f" {np.median(c_est) * 1000:.1f} ms over {len(t_est)} runs (the search alternately:"
          f" {np.median(t_paper) * 1000:.1f} ms wall, CPU {np.median(c_paper) * 1000:.1f} ms);"
          f" correction"
          f" {est.angle_deg:.2f} deg, penetration {est.penetration_after * 1e3:.2f} mm; hand"
          f" orientation error 8.00 deg -> {residual(est.R):.2f} deg (search:"
          f" {residual(paper.R):.2f} deg)")  # fmt: skip
    # The same grasp carried 20 cm and turned 30° about the vertical with the error held in
    # the tracker's frame, 3DTM's pose after exact: the after-pose term's cost (and gain).
    ev = after_scene(P, pivot, R_err)
    reorient(segs, pivot, P, est_cfg, True, after=ev)  # warm-up
    c_after, t_after = [], []
    for _ in range(args.repeats):
        t, c = time.perf_counter(), time.process_time()
        est_after = reorient(segs, pivot, P, est_cfg, True, after=ev)
        t_after.append(time.perf_counter() - t)
        c_after.append(time.process_time() - c)
    print(f"reorient='estimate' with the pose after the task ({len(ev.points_O)} points):"
          f" median {np.median(t_after) * 1000:.1f} ms wall, CPU"
          f" {np.median(c_after) * 1000:.1f} ms; hand orientation error 8.00 deg ->"
          f" {residual(est_after.R):.2f} deg")  # fmt: skip
    if args.captured:
        files = sorted(glob.glob(os.path.join(args.captured, "*.pkl")))
        grasps = [e for f in files for e in pickle.loads(open(f, "rb").read())]
        # "estimate+hold": with the two hold frames the pickles hold ("hold2",
        # GraspConfig.hold_frames = 2), as the pipeline passes them.
        per = {"paper": [], "estimate": [], "estimate+hold": []}
        cpu_per = {k: [] for k in per}
        for e in grasps:
            for name in per:
                cfg = dataclasses.replace(SearchConfig(), reorient=name.split("+")[0])
                more = {}
                if name.endswith("+hold") and e["touched"]:
                    more = {"hold": e.get("hold2")}
                t, c = time.perf_counter(), time.process_time()
                reorient(e["seg"], e["pivot"], e["points"], cfg, e["touched"], **more)
                per[name].append(time.perf_counter() - t)
                cpu_per[name].append(time.process_time() - c)
        for name, ts in per.items():
            cs = cpu_per[name]
            print(f"Pass 2 per grasp, '{name}', {len(ts)} captured grasps: wall median"
                  f" {np.median(ts) * 1000:.1f} ms, p90 {np.percentile(ts, 90) * 1000:.1f} ms,"
                  f" max {np.max(ts) * 1000:.1f} ms; CPU median {np.median(cs) * 1000:.1f} ms,"
                  f" p90 {np.percentile(cs, 90) * 1000:.1f} ms,"
                  f" max {np.max(cs) * 1000:.1f} ms")  # fmt: skip
    try:
        print(f"cpu affinity: {sorted(os.sched_getaffinity(0))}; load average: "
              f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}")  # fmt: skip
    except (AttributeError, OSError):
        pass


if __name__ == "__main__":
    main()
