"""Benchmark of the ray-cast depth renderer: 640 x 480, a table and two meshed objects.

Run: .venv/bin/python bench/bench_render.py
"""

from __future__ import annotations

import os
import time

import numpy as np
import trimesh

from grasptrace.simulate.render import backproject, default_camera, render_depth
from grasptrace.transforms import make_transform, rot_z


def scene():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)  # 5120 faces
    sphere.apply_translation([0.08, 0.05, 0.05])
    cylinder = trimesh.creation.cylinder(radius=0.035, height=0.12, sections=700)  # 2796 faces
    cylinder.apply_transform(make_transform(rot_z(0.3), [-0.1, -0.02, 0.06]))
    return [sphere, cylinder]


def timed(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, np.array(times)


def main() -> None:
    meshes = scene()
    n_faces = [len(m.faces) for m in meshes]
    K, T = default_camera(look_at=(0, 0, 0.03), distance=0.9, elevation_deg=60.0)
    rng = np.random.default_rng(0)
    render_depth(meshes, K, T, rng=rng)  # warm-up
    cases = {
        "table only": [],
        "table + 2 objects": meshes,
    }
    print(f"image {K['width']}x{K['height']}, object faces {n_faces} (total {sum(n_faces)})")
    print("load average before (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    for name, ms in cases.items():
        depth, times = timed(lambda ms=ms: render_depth(ms, K, T, rng=rng), 10)
        print(
            f"{name:20s} median {1e3 * np.median(times):7.1f} ms  min {1e3 * times.min():7.1f} ms"
            f"  max {1e3 * times.max():7.1f} ms  (10 runs), valid pixels {np.count_nonzero(depth)}"
        )
    K2, T2 = default_camera(look_at=(0, 0, 0.03), distance=0.35, elevation_deg=60.0)
    near, times = timed(lambda: render_depth(meshes, K2, T2, rng=rng), 10)
    print(
        f"{'close-up (0.35 m)':20s} median {1e3 * np.median(times):7.1f} ms"
        f"  (10 runs), valid pixels {np.count_nonzero(near)}"
    )
    depth = render_depth(meshes, K, T, rng=rng)
    _, times = timed(lambda: backproject(depth, 0.0001, K, T), 10)
    print(f"{'backproject':20s} median {1e3 * np.median(times):7.1f} ms  (10 runs)")


if __name__ == "__main__":
    main()
