"""A tiny, independent builder of recording bundles for the io tests.

It writes the files of recording.md by hand (not with grasptrace.writer), so that the reader
is checked against the spec rather than against our own writer.
"""

from __future__ import annotations

import pathlib

import numpy as np
import trimesh
from PIL import Image

from grasptrace.hand import GLOVE18_COLUMNS, KEYPOINT_NAMES

TOML = """format = "grasptrace-recording/1"
hand = "right"
description = "test bundle"

[subject]
hand_length = 0.18
hand_breadth = 0.08

[glove]
file = "glove.csv"
sensors = 18
units = "deg"

[tracker]
file = "tracker.csv"
position_units = "cm"
orientation = "azimuth-elevation-roll"
T_world_source = [[1,0,0,0.1],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]
T_sensor_hand = [[1,0,0,-0.03],[0,1,0,0],[0,0,1,-0.02],[0,0,0,1]]

[[range]]
role = "before"
file = "range/before.png"
kind = "depth-png"
depth_scale = 0.001
intrinsics = { fx = 50.0, fy = 50.0, cx = 31.5, cy = 23.5, width = 64, height = 48 }
T_world_camera = [[1,0,0,0],[0,-1,0,0],[0,0,-1,1.0],[0,0,0,1]]

[[objects]]
name = "box"
file = "objects/box.ply"
units = "m"
"""


def write_csv(path: pathlib.Path, header, rows: np.ndarray, fmt: str = "%.9g") -> None:
    lines = [",".join(header)]
    for row in rows:
        lines.append(",".join("" if np.isnan(v) else fmt % v for v in row))
    path.write_text("\n".join(lines) + "\n")


def make_bundle(root: pathlib.Path, *, toml: str = TOML, glove_rate=100.0, tracker_rate=60.0,
                duration=2.0, tracker_start=0.05) -> pathlib.Path:  # fmt: skip
    root.mkdir(parents=True, exist_ok=True)
    (root / "recording.toml").write_text(toml)
    tg = np.arange(0, duration, 1 / glove_rate)
    glove = np.column_stack([tg, 10 + 5 * np.sin(tg)[:, None] * np.ones((1, 18))])
    write_csv(root / "glove.csv", ["t", *GLOVE18_COLUMNS], glove)
    tt = np.arange(tracker_start, duration, 1 / tracker_rate)
    # x moves at 10 cm/s; azimuth turns at 10 deg/s.
    tracker = np.column_stack(
        [tt, 10 * tt, np.full_like(tt, 2.0), np.full_like(tt, 3.0), 10 * tt, 0 * tt, 0 * tt]
    )
    write_csv(root / "tracker.csv", ["t", "x", "y", "z", "azimuth", "elevation", "roll"], tracker)
    (root / "range").mkdir(exist_ok=True)
    depth = np.full((48, 64), 1000, dtype=np.uint16)  # a plane 1 m from the camera: z = 0
    depth[0, 0] = 0
    Image.fromarray(depth).save(root / "range" / "before.png")
    (root / "objects").mkdir(exist_ok=True)
    trimesh.creation.box((0.05, 0.04, 0.03)).export(root / "objects" / "box.ply")
    return root


def write_keypoint_bundle(root: pathlib.Path, kp: np.ndarray, t: np.ndarray,
                          extra: str = "") -> pathlib.Path:  # fmt: skip
    root.mkdir(parents=True, exist_ok=True)
    (root / "recording.toml").write_text(
        'format = "grasptrace-recording/1"\nhand = "right"\n\n[keypoints]\n'
        f'file = "keypoints.csv"\nunits = "m"\n{extra}'
    )
    header = ["t"] + [f"{k}_{a}" for k in KEYPOINT_NAMES for a in "xyz"]
    write_csv(root / "keypoints.csv", header, np.column_stack([t, kp.reshape(len(t), -1)]))
    return root
