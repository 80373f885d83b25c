"""Benchmark of the Pass-2 re-orientation search (4,161 candidates, 1,000 object points).

A right hand (default size) in a power grasp around a cylinder of radius 3 cm (1,000 surface
points: 40 around x 25 along 12 cm), the hand then perturbed by 8 degrees about a fixed axis
through the wrist (the pivot). Times the search (median of repeated runs, one core) and the
plain-loop reference on the same input, checks they agree, and measures the search's peak
memory with tracemalloc (numpy allocations are traced).

Run: .venv/bin/python bench/bench_search.py
"""

import os

os.environ["OMP_NUM_THREADS"] = "1"
os.environ["OPENBLAS_NUM_THREADS"] = "1"

import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

from grasptrace import hand  # noqa: E402
from grasptrace.rotations import axis_angle_matrices  # noqa: E402
from grasptrace.search import reorient, reorient_brute_force  # noqa: E402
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
    return segs.transformed(make_transform(R, pivot - R @ pivot)), pivot, P


def main():
    segs, pivot, P = scene()
    reorient(segs, pivot, P)  # warm-up (imports, candidate cache)
    times = []
    for _ in range(7):
        t = time.perf_counter()
        fast = reorient(segs, pivot, P)
        times.append(time.perf_counter() - t)
    t = time.perf_counter()
    ref = reorient_brute_force(segs, pivot, P)
    t_ref = time.perf_counter() - t
    same = (
        fast.candidate_index == ref.candidate_index
        and fast.n_feasible == ref.n_feasible
        and np.array_equal(fast.distance_after, ref.distance_after)
        and fast.cost_after == ref.cost_after
    )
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
    print(f"segment-candidate pairs evaluated: {fast.n_evaluated} of {4161 * 16}")
    print(f"search: median {med * 1000:.1f} ms over {len(times)} runs "
          f"(min {min(times) * 1000:.1f}, max {max(times) * 1000:.1f})")  # fmt: skip
    print(f"plain loop reference: {t_ref * 1000:.0f} ms (1 run); ratio {t_ref / med:.1f}x")
    print(f"same result as the reference: {same}")
    print(f"peak memory of one search (tracemalloc): {peak / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
