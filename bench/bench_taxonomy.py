"""Benchmark of the contact web, virtual fingers and taxonomy (analysis.md §4).

Two scenes from the real forward kinematics of the default HandModel, with the objects
sampled by grasptrace.surface at the spec's spacing (clip(diagonal/40, 4, 7.5 mm)):

- the paper's cylinder (radius 3 cm, thumb abducted by 60° and touching): expected
  ``volar.cylindrical.type2``;
- the paper's stick (radius 8 mm, five fingertips, middle segments within 1 cm): expected
  ``nonvolar.composite.prismatic_pinch``.

It measures (1) the time of contact_web, virtual_fingers and classify_grasp per grasp frame,
(2) how often the label survives random errors of the hand pose: a rotation about the wrist by
a fixed angle about a random axis, or a translation by a fixed distance in a random direction
(the paper notes that "the specific category is sensitive to orientation and position errors").

Run: .venv/bin/python bench/bench_taxonomy.py
"""

from __future__ import annotations

import collections
import math
import time

import numpy as np
import trimesh

from grasptrace.contacts import contact_web
from grasptrace.fingers import virtual_fingers
from grasptrace.grasp import GraspConfig, recognize_grasp
from grasptrace.hand import GLOVE18_COLUMNS, HandModel, segments_from_glove
from grasptrace.surface import OrientedPoints, oriented_points_from_mesh
from grasptrace.taxonomy import classify_grasp
from grasptrace.transforms import apply_transform, make_transform, rot_x

MODEL = HandModel()
CYLINDER_POSTURE = {
    "index_mcp": 68, "index_pip": 46, "middle_mcp": 68, "middle_pip": 52,
    "ring_mcp": 56, "ring_pip": 54, "little_mcp": 44, "little_pip": 40,
    "thumb_rotate": 0, "thumb_abduction": 60, "thumb_mcp": 5, "thumb_ip": 20,
}  # fmt: skip
STICK_POSTURE = {
    "index_mcp": 57, "index_pip": 30, "middle_mcp": 54, "middle_pip": 39,
    "ring_mcp": 45, "ring_pip": 39, "little_mcp": 57, "little_pip": 3,
    "thumb_rotate": 40, "thumb_abduction": 40, "thumb_mcp": 10, "thumb_ip": 75,
}  # fmt: skip
SCENES = {
    # name: (posture, cylinder radius m, axis (x, z) in H, expected leaf)
    "cylinder": (
        CYLINDER_POSTURE,
        0.03,
        (0.06, -(MODEL.palm_half_thickness + 0.033)),
        "volar.cylindrical.type2",
    ),
    "stick": (STICK_POSTURE, 0.008, (0.095, -0.075), "nonvolar.composite.prismatic_pinch"),
}


def scene(posture, radius, axis_xz):
    g = np.zeros((1, 18))
    for k, v in posture.items():
        g[0, GLOVE18_COLUMNS.index(k)] = math.radians(v)
    _, seg = segments_from_glove(g, np.eye(4)[None], MODEL)
    # trimesh cylinders run along z: turn the axis onto H's y and put it at axis_xz.
    mesh = trimesh.creation.cylinder(radius=radius, height=0.25, sections=64)
    T_H_O = make_transform(rot_x(-math.pi / 2), np.array([axis_xz[0], 0.02, axis_xz[1]]))
    obj_O = oriented_points_from_mesh(mesh)
    obj = OrientedPoints(
        apply_transform(T_H_O, obj_O.points), obj_O.normals @ T_H_O[:3, :3].T, obj_O.spacing
    )
    return seg.frame(0), obj


def label_of(seg, obj):
    # the pipeline's chain (grasp.recognize_grasp) for a hand placed exactly: no search
    g = recognize_grasp(seg, np.zeros(3), obj, config=GraspConfig(reorient=False))
    return g.label, g.web, g.fingers


def random_unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def rotation(axis, angle):
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def main() -> None:
    rng = np.random.default_rng(20240601)
    trials = 200
    for name, (posture, radius, axis_xz, expected) in SCENES.items():
        seg, obj = scene(posture, radius, axis_xz)
        label, web, vf = label_of(seg, obj)
        print(f"\n== {name}: {len(obj.points)} object points, spacing {obj.spacing * 1000:.2f} mm")
        print(f"nominal label: {label.id} (expected {expected})")
        print(f"touching: {', '.join(web.touching_segments)}")
        print("virtual fingers:", " | ".join(", ".join(g.members) for g in vf.groups))
        for step in label.path:
            print("   ", step)

        times = {"contact_web": [], "virtual_fingers": [], "classify_grasp": []}
        for _ in range(30):
            t0 = time.perf_counter()
            w = contact_web(seg, obj)
            t1 = time.perf_counter()
            v = virtual_fingers(w)
            t2 = time.perf_counter()
            classify_grasp(w, v, seg)
            t3 = time.perf_counter()
            times["contact_web"].append(t1 - t0)
            times["virtual_fingers"].append(t2 - t1)
            times["classify_grasp"].append(t3 - t2)
        for k, v in times.items():
            print(f"time {k}: median {np.median(v) * 1e3:.2f} ms over 30 runs")

        print(f"label under pose errors ({trials} random trials each; wrist = H origin):")
        for kind, sizes in (("rotation_deg", (1.0, 2.0, 4.0, 8.0)), ("shift_mm", (2.0, 5.0, 10.0))):
            for size in sizes:
                counts = collections.Counter()
                for _ in range(trials):
                    u = random_unit(rng)
                    if kind == "rotation_deg":
                        T = make_transform(rotation(u, math.radians(size)), np.zeros(3))
                    else:
                        T = make_transform(np.eye(3), u * size / 1000)
                    counts[label_of(seg.transformed(T), obj)[0].id] += 1
                kept = counts[expected] / trials
                others = ", ".join(f"{k} {c}" for k, c in counts.most_common() if k != expected)
                print(f"  {kind} {size:g}: expected label {kept:.0%}; others: {others or '-'}")


if __name__ == "__main__":
    main()
