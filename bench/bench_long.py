"""Long recordings in bounded memory: a 2-hour, 120 Hz glove + tracker recording.

Two kinds of bundle (``--scene``):

- ``ntask`` (the default): a simulated multi-subtask demonstration WITH objects and range
  images (``simulate("ntask", seed=--seed)``, glove and tracker at ``--rate``), preceded by the
  subject waiting with the hand at its first pose (postural sway and tremor) for the rest of
  the ``--minutes``. The analysis localizes the objects and recognizes the grasps, so the
  report builds its grasp views (the hand segments at each grasp frame) and object views from a
  two-hour timeline: the path that must not build every frame's segments.
- ``none``: the original synthetic bundle without objects (the hand reaches, stops, closes the
  fingers, carries, stops, opens and departs, again and again: many subtasks).

Then runs ``python -m grasptrace analyze`` (task.json, CSVs, report_inputs.npz and the report)
and ``python -m grasptrace report`` (the report again, from the folder alone) in subprocesses
and reports each one's wall time and peak resident memory (``os.wait4`` of that child,
measured, not estimated), plus the time to read the two CSV files alone.

Usage::

    python bench/bench_long.py [--minutes 120] [--rate 120] [--scene ntask|none] [--seed 4]
                               [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from grasptrace.csvio import read_numeric_csv
from grasptrace.hand import GLOVE18_COLUMNS

TOML = """format = "grasptrace-recording/1"
hand = "right"
description = "bench_long: repeated pick-and-place, synthetic"

[glove]
file = "glove.csv"
sensors = 18
units = "deg"

[tracker]
file = "tracker.csv"
position_units = "cm"
orientation = "azimuth-elevation-roll"
"""

CYCLE_S = 20.0  # one subtask: reach 4 s, close 1 s, carry 6 s, open 1 s, depart 4 s, rest 4 s


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def synthesize(n: int, rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (n,), glove degrees (n, 18), tracker rows (n, 6): x, y, z cm, azimuth, elev, roll)."""
    t = np.arange(n) / rate
    c = np.mod(t, CYCLE_S)
    # Flexion: open 5 deg, closed 55 deg; closes over [4, 5] s, opens over [11, 12] s.
    close = _smoothstep(c - 4.0) - _smoothstep(c - 11.0)
    rng = np.random.default_rng(0)
    glove = 5 + 50 * close[:, None] * np.ones((1, 18)) + rng.normal(0, 0.5, (n, 18))
    glove[:, [0, 1, 2, 3]] *= 0.6  # thumb joints flex less
    # Position (cm): reach from home to the object over [0, 4], stand still, carry 20 cm over
    # [5, 11], stand, go home over [12, 16], rest.
    reach = _smoothstep(c / 4.0)
    carry = _smoothstep((c - 5.0) / 6.0)
    depart = _smoothstep((c - 12.0) / 4.0)
    x = 30 * reach * (1 - depart) + 20 * carry * (1 - depart)
    y = 10 * np.sin(2 * np.pi * t / 600.0)
    z = 25 - 15 * reach * (1 - depart)
    tracker = np.column_stack([x, y, z, 5 * np.sin(c / 3), 0 * t, 0 * t])
    tracker[:, :3] += rng.normal(0, 0.05, (n, 3))
    return t, glove, tracker


def write_bundle(root: pathlib.Path, minutes: float, rate: float) -> int:
    n = int(round(minutes * 60 * rate))
    t, glove, tracker = synthesize(n, rate)
    root.mkdir(parents=True, exist_ok=True)
    (root / "recording.toml").write_text(TOML)
    np.savetxt(root / "glove.csv", np.column_stack([t, glove]), delimiter=",",
               fmt=["%.6f"] + ["%.3f"] * 18, header=",".join(("t", *GLOVE18_COLUMNS)),
               comments="")  # fmt: skip
    np.savetxt(root / "tracker.csv", np.column_stack([t, tracker]), delimiter=",",
               fmt=["%.6f"] + ["%.4f"] * 6, header="t,x,y,z,azimuth,elevation,roll",
               comments="")  # fmt: skip
    return n


# [ours] the waiting subject: postural sway of the hand ~1 cm and ~1 deg over tens of seconds
# (a seated person's hand drifts slowly, it is never still) plus sensor-level jitter.
SWAY_CM, SWAY_PERIOD_S, SWAY_DEG = 1.0, 37.0, 1.0
WAIT_GLOVE_NOISE_DEG, WAIT_TRACKER_NOISE_CM = 0.5, 0.05


def write_scene_bundle(root: pathlib.Path, minutes: float, rate: float, scenario: str,
                       seed: int) -> tuple[int, float]:  # fmt: skip
    """A simulated demonstration with objects and range images, after a long wait.

    Returns (frames, demonstration length in s). The wait comes first, so the demonstration's
    range images (taken before and after its task) stay true for the whole bundle.
    """
    from grasptrace.simulate import simulate

    episode = root.parent / "episode"
    simulate(scenario, episode, seed=seed, overwrite=True, glove_rate_hz=rate,
             tracker_rate_hz=rate)  # fmt: skip
    glove = read_numeric_csv(episode / "glove.csv", ("t", *GLOVE18_COLUMNS), label="glove.csv")
    tracker = read_numeric_csv(episode / "tracker.csv",
                               ("t", "x", "y", "z", "azimuth", "elevation", "roll"),
                               label="tracker.csv")  # fmt: skip
    t0 = min(glove[0, 0], tracker[0, 0])
    length = max(glove[-1, 0], tracker[-1, 0]) - t0
    n_wait = max(0, int(round(minutes * 60 * rate - length * rate)))
    wait_s = n_wait / rate
    tw = np.arange(n_wait) / rate  # the wait, then the demonstration shifted to start after it
    rng = np.random.default_rng(seed)
    # Sway that is zero at the join (no jump into the demonstration's first pose).
    phase = np.sin(2 * np.pi * (tw - wait_s) / SWAY_PERIOD_S)
    g0 = glove[np.isfinite(glove).all(axis=1)][0, 1:]
    gw = g0 + rng.normal(0.0, WAIT_GLOVE_NOISE_DEG, (n_wait, g0.size))
    k0 = tracker[np.isfinite(tracker).all(axis=1)][0, 1:]
    tr = np.tile(k0, (n_wait, 1))
    tr[:, :3] += SWAY_CM * phase[:, None] * np.array([1.0, 0.6, 0.3])
    tr[:, :3] += rng.normal(0.0, WAIT_TRACKER_NOISE_CM, (n_wait, 3))
    tr[:, 3:] += SWAY_DEG * phase[:, None] * np.array([1.0, 0.5, 0.5])
    root.mkdir(parents=True, exist_ok=True)
    for sub in ("range", "objects"):
        shutil.copytree(episode / sub, root / sub, dirs_exist_ok=True)
    toml = (episode / "recording.toml").read_text()
    label = f'description = "bench_long: {minutes:g} min, a wait then '
    (root / "recording.toml").write_text(toml.replace('description = "', label, 1))
    shift = wait_s - t0
    np.savetxt(root / "glove.csv",
               np.vstack([np.column_stack([tw, gw]), glove + np.r_[shift, np.zeros(18)]]),
               delimiter=",", fmt=["%.6f"] + ["%.3f"] * 18,
               header=",".join(("t", *GLOVE18_COLUMNS)), comments="")  # fmt: skip
    np.savetxt(root / "tracker.csv",
               np.vstack([np.column_stack([tw, tr]), tracker + np.r_[shift, np.zeros(6)]]),
               delimiter=",", fmt=["%.6f"] + ["%.4f"] * 6,
               header="t,x,y,z,azimuth,elevation,roll", comments="")  # fmt: skip
    shutil.rmtree(episode)
    return n_wait + len(tracker), float(length)


def _measured(argv: list[str], env: dict):
    """Run ``argv``; (result, wall s, CPU s, peak RSS MB) of that process alone.

    The command runs as the only child of a fresh wrapper process (this file with ``--child``)
    that prints its ``RUSAGE_CHILDREN``: in this process the peak would be the largest of all
    children run so far.
    """
    wrapper = [sys.executable, __file__, "--child", "--", *argv]
    t0 = time.perf_counter()
    proc = subprocess.run(wrapper, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines or not lines[-1].startswith("rusage "):
        return proc, wall, float("nan"), float("nan")
    _, cpu, peak_kib = lines[-1].split()
    return proc, wall, float(cpu), float(peak_kib) / 1024  # KiB on Linux


def _child_main(argv: list[str]) -> int:
    import resource

    proc = subprocess.run(argv, capture_output=True, text=True)
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    sys.stderr.write(proc.stderr)
    if proc.returncode != 0:
        sys.stdout.write(proc.stdout)
        return proc.returncode
    print(f"rusage {ru.ru_utime + ru.ru_stime:.3f} {ru.ru_maxrss}")
    return 0


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        return _child_main(sys.argv[3:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=120.0)
    ap.add_argument("--rate", type=float, default=120.0)
    ap.add_argument("--scene", choices=("ntask", "none"), default="ntask",
                    help="simulated objects and range images (ntask) or none")  # fmt: skip
    ap.add_argument("--seed", type=int, default=4, help="simulation seed of the scene")
    ap.add_argument("--keep", metavar="DIR", help="write the bundle here and keep it")
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory(prefix="bench_long-")
    base = pathlib.Path(args.keep) if args.keep else pathlib.Path(tmp.name)
    rec, out = base / "rec", base / "out"
    t0 = time.perf_counter()
    what = "no objects"
    if args.scene != "none":
        what = f"simulate({args.scene!r}, seed={args.seed}) with objects and range images"
    if not (rec / "recording.toml").exists():
        if args.scene == "none":
            n = write_bundle(rec, args.minutes, args.rate)
        else:
            n, length = write_scene_bundle(rec, args.minutes, args.rate, args.scene, args.seed)
            what += f" ({length:.1f} s) after a wait"
    else:
        n = sum(1 for _ in open(rec / "tracker.csv")) - 1
        what += " (kept bundle)"
    mb = {f: os.path.getsize(rec / f) / 1e6 for f in ("glove.csv", "tracker.csv")}
    print(f"bundle: {n} frames ({args.minutes:g} min at {args.rate:g} Hz), {what}, written in"
          f" {time.perf_counter() - t0:.1f} s; glove.csv {mb['glove.csv']:.0f} MB,"
          f" tracker.csv {mb['tracker.csv']:.0f} MB")  # fmt: skip

    t0 = time.perf_counter()
    read_numeric_csv(rec / "glove.csv", ("t", *GLOVE18_COLUMNS), label="glove.csv")
    t_glove = time.perf_counter() - t0
    t0 = time.perf_counter()
    read_numeric_csv(rec / "tracker.csv", ("t", "x", "y", "z", "azimuth", "elevation", "roll"),
                     label="tracker.csv")  # fmt: skip
    t_tracker = time.perf_counter() - t0
    print(f"csv read: glove {t_glove:.2f} s, tracker {t_tracker:.2f} s")

    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}  # one core  # fmt: skip
    argv = [sys.executable, "-m", "grasptrace", "analyze", str(rec), "-o", str(out), "-q",
            "--force"]  # fmt: skip
    proc, wall, cpu, peak_mb = _measured(argv, env)
    if proc.returncode != 0:
        print(proc.stdout, proc.stderr, sep="\n")
        print(f"analyze failed with exit code {proc.returncode}")
        return 1
    doc = json.loads((out / "task.json").read_text())
    located = [st for st in doc["subtasks"] if (st.get("object") or {}).get("name")]
    views = sorted(p.name for p in (out / "report_files").glob("grasp_*.png"))
    print(f"analyze: {wall:.1f} s wall, {cpu:.1f} s CPU, peak RSS {peak_mb:.0f} MB;"
          f" {len(doc['subtasks'])} subtasks ({len(located)} with an object),"
          f" {len(doc['warnings'])} warnings; report grasp views {len(views)}")  # fmt: skip
    print("timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in doc["timings_s"].items()))
    sizes = {p.name: p.stat().st_size / 1e6 for p in out.iterdir() if p.is_file()}
    print("outputs (MB): " + ", ".join(f"{k} {v:.2f}" for k, v in sorted(sizes.items())))

    rproc, rwall, rcpu, rpeak = _measured(
        [sys.executable, "-m", "grasptrace", "report", "-q", str(out)], env
    )
    if rproc.returncode != 0:
        print(rproc.stdout, rproc.stderr, sep="\n")
        print(f"report failed with exit code {rproc.returncode}")
        return 1
    rviews = sorted(p.name for p in (out / "report_files").glob("grasp_*.png"))
    print(f"report from the folder: {rwall:.1f} s wall, {rcpu:.1f} s CPU, peak RSS"
          f" {rpeak:.0f} MB; grasp views {len(rviews)}")  # fmt: skip
    mem_ok = peak_mb < 2048 and rpeak < 2048
    print(f"target peak RSS < 2048 MB (analyze and report): {'met' if mem_ok else 'NOT met'};"
          f" target analyze wall < 60 s: {'met' if wall < 60 else 'NOT met'}"
          f" (wall time depends on the machine's load: CPU {cpu:.1f} s)")  # fmt: skip
    if args.scene != "none" and not views:
        print("the report drew no grasp view: the per-frame hand segments were not exercised")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
