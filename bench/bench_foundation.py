"""Foundation benchmarks: bundle load time and forward-kinematics throughput (one core).

Run: .venv/bin/python bench/bench_foundation.py
Targets (issue 2): a 60 s, 100 Hz glove + tracker recording with two 640x480 range images loads
in under 0.5 s; forward kinematics runs at >= 200,000 frames/s on one core.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from grasptrace.hand import HandModel, glove_to_keypoints_H  # noqa: E402
from grasptrace.io import load_recording  # noqa: E402
from grasptrace.simulate.render import default_camera, render_depth  # noqa: E402
from grasptrace.writer import (  # noqa: E402
    DepthImage,
    GloveStream,
    ObjectModel,
    TrackerStream,
    write_recording,
)


def machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        name = next(ln.split(":", 1)[1].strip() for ln in out.splitlines() if "Model name" in ln)
    except Exception:
        name = platform.processor() or "unknown CPU"
    return f"{name}, {os.cpu_count()} cores, Python {platform.python_version()}"


def timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def make_recording(root: Path) -> Path:
    rng = np.random.default_rng(0)
    t = np.arange(0, 60, 0.01)
    glove = GloveStream(t, 20 + 10 * rng.standard_normal((t.size, 18)), 18)
    pos = np.column_stack([10 * np.sin(t), 5 * np.cos(t), 20 + 0 * t])
    ori = np.column_stack([10 * np.sin(0.3 * t), 5 * np.cos(0.2 * t), 0 * t])
    tracker = TrackerStream(t + 0.003, pos, ori)
    box = trimesh.creation.box((0.08, 0.06, 0.1))
    box.apply_translation([0, 0, 0.05])
    intr, T_W_C = default_camera()
    images = []
    for role in ("before", "after"):
        depth = render_depth([box], intr, T_W_C, rng=1)
        images.append(DepthImage(role, depth, 1e-4, intr, T_W_C))
    obj = ObjectModel("box", trimesh.creation.box((0.08, 0.06, 0.1)))
    return write_recording(root, glove=glove, tracker=tracker, range_images=images, objects=[obj])


def main() -> None:
    print(f"machine: {machine()}")
    with tempfile.TemporaryDirectory() as tmp:
        rec = make_recording(Path(tmp) / "rec")
        load_recording(rec)  # warm caches (imports, file cache)
        full = timed(lambda: load_recording(rec), 7)
        hand_only = timed(lambda: load_recording(rec, load_range=False), 7)
    print(
        f"load 60 s @ 100 Hz glove+tracker + two 640x480 depth PNGs: median"
        f" {statistics.median(full) * 1000:.0f} ms (min {min(full) * 1000:.0f} ms);"
        f" without range images {statistics.median(hand_only) * 1000:.0f} ms"
        f" (target < 500 ms)"
    )
    rng = np.random.default_rng(0)
    n = 200_000
    glove = np.deg2rad(rng.uniform(0, 80, (n, 18)))
    model = HandModel()
    glove_to_keypoints_H(glove[:1000], model)
    fk = timed(lambda: glove_to_keypoints_H(glove, model), 5)
    # Baseline in the same run: one frame at a time through the same function.
    m = 2000
    loop = timed(lambda: [glove_to_keypoints_H(glove[i], model) for i in range(m)], 3)
    rate = n / statistics.median(fk)
    loop_rate = m / statistics.median(loop)
    print(
        f"forward kinematics: {rate:,.0f} frames/s batched ({n} frames, median of 5);"
        f" {loop_rate:,.0f} frames/s one frame per call; ratio {rate / loop_rate:.0f}x"
        f" (target >= 200,000 frames/s)"
    )


if __name__ == "__main__":
    main()
