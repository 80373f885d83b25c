"""Tests of the recording-bundle writer: TOML, CSV, PNG, PLY and JSON round trips, atomicity."""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.spatial.transform import Rotation

from grasptrace.errors import OutputError
from grasptrace.hand import GLOVE18_COLUMNS, GLOVE22_COLUMNS, KEYPOINT_NAMES
from grasptrace.transforms import make_transform, transform_from_pos_quat_wxyz
from grasptrace.writer import (
    FORMAT,
    DepthImage,
    GloveStream,
    KeypointStream,
    ObjectModel,
    PointCloudImage,
    TrackerStream,
    toml_dumps,
    write_recording,
)

INTRINSICS = {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5, "width": 64, "height": 48}


def read_csv(path):
    """Header and data (NaN for empty fields) of a bundle CSV."""
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    data = np.genfromtxt(path, delimiter=",", skip_header=1, ndmin=2)
    return header, data


def make_streams(rng):
    n = 50
    t = np.sort(rng.uniform(0.0, 5.0, n)) + np.arange(n) * 1e-3
    glove_vals = rng.normal(0.0, 30.0, (n, 18))
    glove_vals[3, 5] = np.nan
    glove_vals[10, :] = np.nan
    glove = GloveStream(t=t, values=glove_vals, sensors=18)
    pos = rng.normal(0.0, 20.0, (n, 3))
    pos[7, 1] = np.nan
    aer = rng.uniform(-80, 80, (n, 3))
    T_ws = make_transform(Rotation.from_euler("z", 30, degrees=True).as_matrix(), [0.1, 0.2, 0.3])
    tracker = TrackerStream(t=t + 0.004, position=pos, orientation_values=aer, T_world_source=T_ws)
    kp = rng.normal(0.0, 0.1, (n, 21, 3))
    kp[4, 8] = np.nan
    keypoints = KeypointStream(t=t, keypoints=kp)
    return glove, tracker, keypoints


def test_toml_emitter_round_trips_through_tomllib():
    doc = {
        "format": FORMAT,
        "text": 'quote " backslash \\ newline \n tab \t ctrl \x01 del \x7f unicode é ✓',
        "small": 1e-05,
        "big": 1.2345678901234567e300,
        "neg": -0.1,
        "whole": 3.0,
        "int": -42,
        "flag": True,
        "off": False,
        "matrix": np.eye(4),
        "mixed": [1, 2, 3],
        "odd key.with dots": "x",
        "numpy_scalar": np.float64(0.25),
        "table": {"a": 1, "inline": {"fx": 525.0, "width": np.int64(640)}, "arr": [[1.5, 2.5]]},
        "rows": [{"role": "before", "k": 1}, {"role": "after", "k": 2.5}],
    }
    text = toml_dumps(doc)
    back = tomllib.loads(text)
    expected = json.loads(json.dumps(doc, default=lambda o: o.tolist()))
    assert back == expected
    assert back["matrix"] == np.eye(4).tolist()
    assert isinstance(back["whole"], float) and isinstance(back["int"], int)
    # top-level scalars must precede the tables
    assert text.index("flag") < text.index("[table]") < text.index("[[rows]]")


@pytest.mark.parametrize("bad", [math.nan, math.inf, None, object()])
def test_toml_emitter_refuses_values_toml_cannot_hold(bad):
    with pytest.raises(OutputError, match="recording.toml t.x"):
        toml_dumps({"t": {"x": bad}})


def test_full_bundle_round_trips(tmp_path):
    rng = np.random.default_rng(1)
    glove, tracker, keypoints = make_streams(rng)
    depth = rng.integers(0, 65536, (48, 64)).astype(np.uint16)
    depth[0, 0], depth[1, 1] = 0, 65535
    T_wc = make_transform(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 1.0])
    cloud = rng.normal(0.0, 0.3, (100, 3))
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    track_t = np.array([0.0, 1.0, 2.0])
    track_T = make_transform(
        Rotation.random(3, random_state=2).as_matrix(), rng.normal(0, 1, (3, 3))
    )
    truth = {"subtasks": [{"object": "box", "grasp_time": 1.5, "T": np.eye(4)}], "noise": {}}
    path = write_recording(
        tmp_path / "rec",
        hand="left",
        description='pick "it" up\nthen place',
        subject={"hand_length": 0.2, "hand_breadth": 0.09},
        glove=glove,
        tracker=tracker,
        keypoints=keypoints,
        range_images=[
            DepthImage("before", depth, 0.0001, INTRINSICS, T_wc),
            PointCloudImage("after", cloud),
        ],
        objects=[ObjectModel("box", box, track=(track_t, track_T))],
        truth=truth,
        source={"importer": "test", "file": "x.bvh", "sha256": "ab" * 32},
        extra_files={"camera/000001.png": b"\x89PNG fake"},
    )
    assert path == tmp_path / "rec"
    meta = tomllib.loads((path / "recording.toml").read_text())
    assert meta["format"] == "grasptrace-recording/1"
    assert meta["hand"] == "left" and meta["description"] == 'pick "it" up\nthen place'
    assert meta["subject"] == {"hand_length": 0.2, "hand_breadth": 0.09}
    assert meta["source"]["sha256"] == "ab" * 32
    assert meta["glove"] == {"file": "glove.csv", "sensors": 18, "units": "deg"}
    assert meta["tracker"]["position_units"] == "cm"
    assert meta["tracker"]["orientation"] == "azimuth-elevation-roll"
    assert np.array_equal(meta["tracker"]["T_world_source"], tracker.T_world_source)
    assert np.array_equal(meta["tracker"]["T_sensor_hand"], np.eye(4))
    assert meta["keypoints"] == {"file": "keypoints.csv", "units": "m"}

    header, data = read_csv(path / "glove.csv")
    assert header == ["t", *GLOVE18_COLUMNS]
    assert np.array_equal(data[:, 0], glove.t)  # exact: repr round-trips float64
    assert np.array_equal(data[:, 1:], glove.values, equal_nan=True)
    assert np.isnan(data[3, 6]) and np.all(np.isnan(data[10, 1:]))
    line4 = (path / "glove.csv").read_text().splitlines()[4].split(",")
    assert line4[6] == ""  # NaN is an empty field

    header, data = read_csv(path / "tracker.csv")
    assert header == ["t", "x", "y", "z", "azimuth", "elevation", "roll"]
    assert np.array_equal(data[:, 1:4], tracker.position, equal_nan=True)
    assert np.array_equal(data[:, 4:], tracker.orientation_values)

    header, data = read_csv(path / "keypoints.csv")
    assert header[:4] == ["t", "wrist_x", "wrist_y", "wrist_z"]
    assert header[-1] == "little_tip_z" and len(header) == 64
    assert header[1 + 3 * 8] == f"{KEYPOINT_NAMES[8]}_x"
    assert np.array_equal(data[:, 1:].reshape(-1, 21, 3), keypoints.keypoints, equal_nan=True)

    before, after = meta["range"]
    assert before == {
        "role": "before",
        "file": "range/before.png",
        "kind": "depth-png",
        "depth_scale": 0.0001,
        "intrinsics": INTRINSICS,
        "T_world_camera": T_wc.tolist(),
    }
    with Image.open(path / "range/before.png") as img:
        assert img.mode == "I;16"
        assert np.array_equal(np.asarray(img), depth)
    assert after == {"role": "after", "file": "range/after.ply", "kind": "points-ply"}
    pc = trimesh.load(path / "range/after.ply")
    np.testing.assert_allclose(pc.vertices, cloud, atol=1e-6)  # PLY stores float32

    (obj,) = meta["objects"]
    assert obj == {
        "name": "box",
        "file": "objects/box.ply",
        "units": "m",
        "track": "objects/box_track.csv",
    }
    mesh = trimesh.load(path / "objects/box.ply", process=False)
    np.testing.assert_allclose(mesh.vertices, box.vertices, atol=1e-7)
    assert np.array_equal(mesh.faces, box.faces)
    header, data = read_csv(path / "objects/box_track.csv")
    assert header == ["t", "x", "y", "z", "qw", "qx", "qy", "qz"]
    assert np.array_equal(data[:, 0], track_t)
    np.testing.assert_allclose(
        transform_from_pos_quat_wxyz(data[:, 1:4], data[:, 4:]), track_T, atol=1e-12
    )

    assert json.loads((path / "truth.json").read_text()) == {
        "subtasks": [{"object": "box", "grasp_time": 1.5, "T": np.eye(4).tolist()}],
        "noise": {},
    }
    assert (path / "camera/000001.png").read_bytes() == b"\x89PNG fake"
    assert [p.name for p in tmp_path.iterdir()] == ["rec"]  # no temporary folder left


def test_quaternion_tracker_raw_glove_and_22_sensors(tmp_path):
    rng = np.random.default_rng(3)
    t = np.arange(20) / 30.0
    q = Rotation.random(20, random_state=4).as_quat()[:, [3, 0, 1, 2]]
    tracker = TrackerStream(
        t=t,
        position=rng.normal(size=(20, 3)),
        orientation_values=q,
        position_units="mm",
        orientation="quaternion-wxyz",
    )
    raw = rng.integers(0, 256, (20, 22)).astype(float)
    gain = np.full(22, 0.6)
    offset = np.arange(22.0)
    glove = GloveStream(t=t, values=raw, sensors=22, units="raw", gain=gain, offset=offset)
    path = write_recording(tmp_path / "rec", glove=glove, tracker=tracker)
    meta = tomllib.loads((path / "recording.toml").read_text())
    assert meta["glove"]["gain"] == gain.tolist() and meta["glove"]["offset"] == offset.tolist()
    assert meta["tracker"]["orientation"] == "quaternion-wxyz"
    header, data = read_csv(path / "tracker.csv")
    assert header == ["t", "x", "y", "z", "qw", "qx", "qy", "qz"]
    assert np.array_equal(data[:, 4:], q)
    header, data = read_csv(path / "glove.csv")
    assert header == ["t", *GLOVE22_COLUMNS]
    assert np.array_equal(data[:, 1:], raw)
    assert not (path / "keypoints.csv").exists() and "range" not in meta and "objects" not in meta


def test_keypoints_only_bundle(tmp_path):
    kp = KeypointStream(t=[0.0, 0.1], keypoints=np.zeros((2, 21, 3)), units="mm")
    path = write_recording(tmp_path / "kp", keypoints=kp)
    meta = tomllib.loads((path / "recording.toml").read_text())
    assert meta["keypoints"]["units"] == "mm" and "glove" not in meta and "tracker" not in meta


def test_existing_path_refused_then_replaced_with_overwrite(tmp_path):
    kp = KeypointStream(t=[0.0, 0.1], keypoints=np.zeros((2, 21, 3)))
    target = tmp_path / "rec"
    write_recording(target, keypoints=kp, description="first", truth={"a": 1})
    with pytest.raises(OutputError, match="already exists"):
        write_recording(target, keypoints=kp, description="second")
    assert tomllib.loads((target / "recording.toml").read_text())["description"] == "first"
    write_recording(target, keypoints=kp, description="second", overwrite=True)
    assert tomllib.loads((target / "recording.toml").read_text())["description"] == "second"
    assert not (target / "truth.json").exists()  # the old bundle is gone, not merged
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec"]


def test_overwrite_never_replaces_a_folder_that_is_not_a_recording(tmp_path):
    kp = KeypointStream(t=[0.0, 0.1], keypoints=np.zeros((2, 21, 3)))
    other = tmp_path / "home"
    other.mkdir()
    (other / "precious.txt").write_text("keep")
    with pytest.raises(OutputError, match="not a recording"):
        write_recording(other, keypoints=kp, overwrite=True)
    assert (other / "precious.txt").read_text() == "keep"
    afile = tmp_path / "file"
    afile.write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        write_recording(afile, keypoints=kp, overwrite=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    write_recording(empty, keypoints=kp, overwrite=True)
    assert (empty / "recording.toml").is_file()


def test_invalid_content_leaves_nothing_behind(tmp_path):
    kp = KeypointStream(t=[0.0, 0.1], keypoints=np.zeros((2, 21, 3)))
    with pytest.raises(OutputError, match="truth.json"):
        write_recording(tmp_path / "rec", keypoints=kp, truth={"x": float("nan")})
    assert list(tmp_path.iterdir()) == []


def test_validation_errors_name_the_problem():
    t = np.arange(3.0)
    with pytest.raises(OutputError, match="strictly increasing"):
        KeypointStream(t=[0.0, 0.0, 1.0], keypoints=np.zeros((3, 21, 3)))
    with pytest.raises(OutputError, match="sensors = 18 or 22"):
        GloveStream(t=t, values=np.zeros((3, 20)), sensors=20)
    with pytest.raises(OutputError, match="gain"):
        GloveStream(t=t, values=np.zeros((3, 18)), sensors=18, units="raw")
    with pytest.raises(OutputError, match="rigid"):
        TrackerStream(
            t=t,
            position=np.zeros((3, 3)),
            orientation_values=np.zeros((3, 3)),
            T_world_source=np.diag([2.0, 1.0, 1.0, 1.0]),
        )
    with pytest.raises(OutputError, match=r"\(n, 4\)"):
        TrackerStream(
            t=t,
            position=np.zeros((3, 3)),
            orientation_values=np.zeros((3, 3)),
            orientation="quaternion-wxyz",
        )
    with pytest.raises(OutputError, match="unit norm"):
        TrackerStream(
            t=t,
            position=np.zeros((3, 3)),
            orientation_values=np.ones((3, 4)),
            orientation="quaternion-wxyz",
        )
    with pytest.raises(OutputError, match="uint16"):
        DepthImage("before", np.zeros((48, 64)), 0.001, INTRINSICS, np.eye(4))
    with pytest.raises(OutputError, match=r"\(48, 64\)"):
        DepthImage("before", np.zeros((10, 10), np.uint16), 0.001, INTRINSICS, np.eye(4))
    with pytest.raises(OutputError, match="'before' or 'after'"):
        PointCloudImage("during", np.zeros((3, 3)))
    with pytest.raises(OutputError, match="object name"):
        ObjectModel("../evil", trimesh.creation.box())


def test_bundle_level_validation(tmp_path):
    t = np.arange(3.0)
    glove = GloveStream(t=t, values=np.zeros((3, 18)), sensors=18)
    with pytest.raises(OutputError, match="glove and tracker together"):
        write_recording(tmp_path / "a", glove=glove)
    with pytest.raises(OutputError, match="or keypoints"):
        write_recording(tmp_path / "b")
    kp = KeypointStream(t=t, keypoints=np.zeros((3, 21, 3)))
    pcs = [PointCloudImage("before", np.zeros((3, 3)), file="range/x.ply")] * 2
    with pytest.raises(OutputError, match="not used twice"):
        write_recording(tmp_path / "c", keypoints=kp, range_images=pcs)
    with pytest.raises(OutputError, match="relative path"):
        write_recording(tmp_path / "d", keypoints=kp, extra_files={"../x": b""})
    assert list(tmp_path.iterdir()) == []


def test_wrist_local_keypoints_frame_round_trip(tmp_path):
    """KeypointStream(frame="wrist") writes [keypoints] frame, which the reader honours."""
    import numpy as np

    from grasptrace.hand import glove_to_keypoints_H
    from grasptrace.io import load_recording
    from grasptrace.track import hand_track
    from grasptrace.writer import KeypointStream, write_recording

    t = np.arange(0, 1, 1 / 30)
    kp = glove_to_keypoints_H(np.zeros((t.size, 18)))
    path = write_recording(tmp_path / "k", keypoints=KeypointStream(t, kp, frame="wrist"))
    rec = load_recording(path)
    assert rec.meta["keypoints"]["frame"] == "wrist"
    assert not hand_track(rec).global_motion
    world = write_recording(tmp_path / "w", keypoints=KeypointStream(t, kp))
    assert "frame" not in load_recording(world).meta["keypoints"]
