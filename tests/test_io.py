"""Tests of the recording-bundle reader (recording.md)."""

from __future__ import annotations

import os

import numpy as np
import pytest
from bundle_factory import TOML, make_bundle, write_csv, write_keypoint_bundle
from scipy.spatial.transform import Rotation

from grasptrace.errors import RecordingError
from grasptrace.hand import GLOVE18_COLUMNS, HandModel, glove_to_keypoints_H
from grasptrace.io import load_recording
from grasptrace.track import hand_track
from grasptrace.transforms import apply_transform, make_transform


def test_load_glove_tracker_bundle(tmp_path):
    rec = load_recording(make_bundle(tmp_path / "b"))
    # Uniform timeline at the slowest rate (tracker 60 Hz), over the common span.
    assert rec.rate_hz == pytest.approx(60.0, rel=1e-6)
    assert rec.t[0] == pytest.approx(0.05)
    assert np.allclose(np.diff(rec.t), 1 / 60)
    assert rec.t[-1] <= 1.99 + 1e-9
    assert rec.model == HandModel("right", 0.18, 0.08)
    # Glove: degrees to radians, linear interpolation of 10 + 5 sin t.
    assert np.allclose(rec.glove_rad[:, 0], np.deg2rad(10 + 5 * np.sin(rec.t)), atol=1e-5)
    # Tracker: cm to m, through T_world_source and T_sensor_hand.
    R = Rotation.from_euler("ZYX", np.column_stack([10 * rec.t, 0 * rec.t, 0 * rec.t]),
                            degrees=True).as_matrix()  # fmt: skip
    p_S = np.column_stack([0.1 * rec.t, np.full(rec.n, 0.02), np.full(rec.n, 0.03)])
    T_W_R = make_transform(np.eye(3), [0.1, 0, 0.5]) @ make_transform(R, p_S)
    assert np.allclose(rec.T_W_Rs, T_W_R, atol=1e-9)
    T_R_H = make_transform(np.eye(3), [-0.03, 0, -0.02])
    assert np.allclose(rec.T_W_Hs, T_W_R @ T_R_H, atol=1e-9)
    assert rec.frame_valid.all() and rec.gaps == ()
    # Range image back-projected: a plane 1 m below the camera lies at z = 0.
    before = rec.range_image("before")
    assert before.points_W.shape == (64 * 48 - 1, 3)
    assert np.allclose(before.points_W[:, 2], 0.0, atol=1e-12)
    u, v = 63, 47
    assert np.allclose(before.points_W[-1], [(u - 31.5) / 50, -(v - 23.5) / 50, 0], atol=1e-12)
    assert np.allclose(before.camera_center_W, [0, 0, 1])
    assert rec.objects[0].name == "box" and np.allclose(rec.objects[0].mesh.extents,
                                                        [0.05, 0.04, 0.03])  # fmt: skip


def test_hand_track_from_glove(tmp_path):
    rec = load_recording(make_bundle(tmp_path / "b"))
    track = hand_track(rec)
    kp_H = glove_to_keypoints_H(rec.glove_rad, rec.model)
    assert np.allclose(track.keypoints_W, apply_transform(rec.T_W_Hs, kp_H))
    assert track.tips_W.shape == (rec.n, 5, 3)
    assert np.allclose(track.pivot_W, rec.T_W_Rs[:, :3, 3])
    assert track.global_motion and track.segments.valid.all()


def test_slerp_orientation_between_samples(tmp_path):
    toml = TOML.replace('orientation = "azimuth-elevation-roll"', 'orientation = "quaternion-wxyz"')
    root = make_bundle(tmp_path / "b", toml=toml)
    # Replace the tracker with two quaternion samples 90 degrees apart about z.
    q0 = [1, 0, 0, 0]
    q1 = [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]
    rows = np.array([[0.0, 0, 0, 0, *q0], [0.2, 0, 0, 0, *q1], [2.0, 0, 0, 0, *q1]])
    write_csv(root / "tracker.csv", ["t", "x", "y", "z", "qw", "qx", "qy", "qz"], rows)
    rec = load_recording(root, rate_hz=100.0)
    i = int(np.argmin(np.abs(rec.t - 0.1)))
    T_S_R = np.linalg.inv(np.array([[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0.5], [0, 0, 0, 1]]))
    R = (T_S_R @ rec.T_W_Rs[i])[:3, :3]
    assert np.degrees(Rotation.from_matrix(R).magnitude()) == pytest.approx(45.0, abs=1e-6)


def test_gap_is_reported_not_bridged(tmp_path):
    root = make_bundle(tmp_path / "b")
    lines = (root / "glove.csv").read_text().splitlines()
    # drop glove rows for t in (1.0, 1.5): a 0.5 s gap
    keep = [ln for ln in lines[1:] if not 1.0 < float(ln.split(",")[0]) < 1.5]
    (root / "glove.csv").write_text("\n".join([lines[0], *keep]) + "\n")
    rec = load_recording(root)
    assert [(g.stream, round(g.start, 2), round(g.end, 2)) for g in rec.gaps] == [
        ("glove", 1.0, 1.5)
    ]
    inside = (rec.t > 1.0) & (rec.t < 1.5)
    assert not rec.frame_valid[inside].any() and rec.frame_valid[~inside].all()
    assert np.isnan(rec.glove_rad[inside]).all()
    assert any("gap of 0.50 s in glove" in w for w in rec.warnings)


def test_missing_fields_drop_rows(tmp_path):
    root = make_bundle(tmp_path / "b")
    lines = (root / "tracker.csv").read_text().splitlines()
    fields = lines[10].split(",")
    fields[3] = ""
    lines[10] = ",".join(fields)
    (root / "tracker.csv").write_text("\n".join(lines) + "\n")
    rec = load_recording(root)
    assert [s.missing_rows for s in rec.streams] == [0, 1]
    assert rec.frame_valid.all()  # one dropped row at 60 Hz is no gap


def test_keypoint_bundle_partial_hand(tmp_path):
    t = np.arange(0, 1, 1 / 30)
    kp_H = glove_to_keypoints_H(np.zeros((t.size, 18)))
    kp = kp_H + np.array([0.5, 0, 0.1])
    kp[:, 20] = np.nan  # little tip never seen
    kp[10:12, 8] = np.nan  # index tip lost for 2 frames (< 0.25 s): interpolated
    root = write_keypoint_bundle(tmp_path / "k", kp, t)
    rec = load_recording(root)
    assert rec.glove_rad is None and rec.keypoints_W.shape == (t.size, 21, 3)
    assert np.isnan(rec.keypoints_W[:, 20]).all()
    assert np.allclose(rec.keypoints_W[10:12, 8], kp_H[10:12, 8] + [0.5, 0, 0.1])
    assert any("little_tip" in w for w in rec.warnings)
    track = hand_track(rec)
    names = ["palm"] + [n for n in __import__("grasptrace.hand").hand.CAPSULE_NAMES]
    assert [names[i] for i in np.flatnonzero(~track.segments.valid[0])] == ["little_dist"]
    assert np.allclose(track.T_W_Hs[:, :3, 3], [0.5, 0, 0.1])


def test_wrist_local_keypoints(tmp_path):
    t = np.arange(0, 1, 1 / 30)
    kp = glove_to_keypoints_H(np.zeros((t.size, 18)))
    rec = load_recording(write_keypoint_bundle(tmp_path / "k", kp, t, 'frame = "wrist"\n'))
    track = hand_track(rec)
    assert not track.global_motion
    assert any("wrist-local" in w for w in track.warnings)


# --------------------------------------------------------------------------- bad input


def _break(tmp_path, edit_toml=None, edit_file=None):
    root = make_bundle(tmp_path / "b")
    if edit_toml:
        (root / "recording.toml").write_text(edit_toml(TOML))
    if edit_file:
        name, fn = edit_file
        p = root / name
        p.write_bytes(fn(p.read_bytes()))
    return root


@pytest.mark.parametrize(
    "edit, pattern",
    [
        (
            lambda s: s.replace("grasptrace-recording/1", "grasptrace-recording/9"),
            r"recording.toml, 'format': expected 'grasptrace-recording/1', found",
        ),
        (lambda s: s.replace('hand = "right"', 'hand = "both"'), r"'hand': expected one of"),
        (
            lambda s: s.replace("sensors = 18", "sensors = 17"),
            r"'glove.sensors': expected 18 or 22",
        ),
        (lambda s: s.replace('units = "deg"', 'units = "degrees"'), r"'glove.units'"),
        (
            lambda s: s.replace('position_units = "cm"', 'position_units = "cms"'),
            r"'tracker.position_units': expected one of 'm', 'cm', 'mm', 'in', found 'cms'",
        ),
        (lambda s: s.replace("[tracker]", "[trackerx]"), r"'tracker': a glove needs a tracker"),
        (lambda s: s.replace('file = "glove.csv"', 'file = "../glove.csv"'), r"leaves the bundle"),
        (lambda s: s.replace('file = "glove.csv"', 'file = "/etc/passwd"'), r"is absolute"),
        (
            lambda s: s.replace('file = "glove.csv"', 'file = "gloves.csv"'),
            r"gloves.csv, 'glove.file': file named in recording.toml does not exist",
        ),
        (
            lambda s: s.replace("[[0,0,0,1]]", "[[0,0,0,1]]").replace(
                "T_world_source = [[1,0,0,0.1]", "T_world_source = [[2,0,0,0.1]"
            ),
            r"'tracker.T_world_source': the 3x3 part is not a rotation",
        ),
        (lambda s: s.replace("width = 64", "width = 65"), r"image is 64x48 pixels, the intrinsics"),
        (
            lambda s: s.replace("depth_scale = 0.001", "depth_scale = -1"),
            r"'range\[0\].depth_scale': expected a positive number",
        ),
        (lambda s: s.replace('role = "before"', 'role = "during"'), r"'range\[0\].role'"),
        (
            lambda s: s + '\n[[objects]]\nname = "box"\nfile = "objects/box.ply"\n',
            r"'objects\[1\].name': object names must be unique",
        ),
        (lambda s: s.replace("hand_length = 0.18", "hand_length = 18"), r"'subject.hand_length'"),
        (
            lambda s: s.replace('format = "', 'format = "x', 1).replace('"x', '"', 1) + "[glove\n",
            r"recording.toml: TOML syntax error",
        ),
        (
            lambda s: s.replace("sensors = 18", 'sensors = "18"'),
            r"'glove.sensors': expected int, found str '18'",
        ),
    ],
)
def test_bad_metadata(tmp_path, edit, pattern):
    with pytest.raises(RecordingError, match=pattern):
        load_recording(_break(tmp_path, edit_toml=edit))


def _set_field(k, j, value):
    """Replace field j of line k (0-based, the header is line 0)."""

    def fn(data: bytes) -> bytes:
        lines = data.decode().splitlines()
        fields = lines[k].split(",")
        fields[j] = value
        lines[k] = ",".join(fields)
        return ("\n".join(lines) + "\n").encode()

    return fn


def _replace_line(k, new):
    def fn(data: bytes) -> bytes:
        lines = data.decode().splitlines()
        lines[k] = new(lines[k])
        return ("\n".join(lines) + "\n").encode()

    return fn


@pytest.mark.parametrize(
    "name, fn, pattern",
    [
        ("glove.csv", lambda b: b"", r"glove.csv: file is empty"),
        ("glove.csv", lambda b: b.split(b"\n")[0] + b"\n", r"glove.csv: file has a header row but"),
        (
            "glove.csv",
            lambda b: b.replace(b"thumb_rotate", b"thumb_rot", 1),
            r"glove.csv, line 1: column 2 of the header is 'thumb_rot', expected 'thumb_rotate'",
        ),
        (
            "glove.csv",
            _replace_line(5, lambda s: s + ",3"),
            r"glove.csv, line 6: expected 19 comma-separated fields, found 20",
        ),
        ("glove.csv", _set_field(7, 1, "abc"), r"glove.csv, line 8: field 2 is not a number: 'abc"),
        ("glove.csv", _set_field(9, 2, "NaN"), r"glove.csv, line 10: non-finite value"),
        (
            "glove.csv",
            _set_field(4, 0, "0.01"),
            r"glove.csv, line 5, 't': time stamp goes backwards",
        ),
        ("glove.csv", _set_field(4, 0, "0.02"), r"glove.csv, line 5, 't': time stamp repeated"),
        ("glove.csv", _set_field(4, 0, ""), r"glove.csv, line 5, 't': time stamp is empty"),
        ("glove.csv", lambda b: b"\x00\x01\x02garbage" * 10, r"glove.csv: file is binary"),
        (
            "glove.csv",
            _set_field(3, 1, "9000"),
            r"glove.csv, line 4, 'thumb_rotate': joint angle .* is beyond ±400°: wrong units",
        ),
        (
            "glove.csv",
            _set_field(3, 1, "1e300"),
            r"glove.csv, line 4, 'thumb_rotate': value 1e\+300 is out of any plausible range",
        ),
        ("range/before.png", lambda b: b[:60], r"range/before.png: cannot read the PNG image"),
        (
            "objects/box.ply",
            lambda b: (
                b"ply\nformat ascii 1.0\nelement vertex 1000000000\n"
                b"property float x\nproperty float y\nproperty float z\nend_header\n"
            ),
            r"objects/box.ply: PLY header claims 1000000000 vertex elements",
        ),
        (
            "objects/box.ply",
            lambda b: (
                b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x"
                b"\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n"
            ),
            r"objects/box.ply: mesh has no faces",
        ),
    ],
)
def test_bad_files(tmp_path, name, fn, pattern):
    with pytest.raises(RecordingError, match=pattern):
        load_recording(_break(tmp_path, edit_file=(name, fn)))


def test_bad_depth_images(tmp_path):
    from PIL import Image

    root = make_bundle(tmp_path / "b")
    Image.fromarray(np.zeros((48, 64, 3), dtype=np.uint8)).save(root / "range" / "before.png")
    with pytest.raises(RecordingError, match="expected a 16-bit single-channel depth image"):
        load_recording(root)
    Image.fromarray(np.zeros((48, 64), dtype=np.uint16)).save(root / "range" / "before.png")
    with pytest.raises(RecordingError, match="no valid pixel"):
        load_recording(root)


def test_symlink_outside_bundle(tmp_path):
    root = make_bundle(tmp_path / "b")
    outside = tmp_path / "outside.csv"
    outside.write_bytes((root / "glove.csv").read_bytes())
    (root / "glove.csv").unlink()
    os.symlink(outside, root / "glove.csv")
    with pytest.raises(RecordingError, match="points outside the bundle"):
        load_recording(root)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any file regardless of permissions")
def test_unreadable_file(tmp_path):
    root = make_bundle(tmp_path / "b")
    (root / "glove.csv").chmod(0)
    with pytest.raises(RecordingError, match="not readable"):
        load_recording(root)


def test_not_a_bundle(tmp_path):
    with pytest.raises(RecordingError, match="recording folder does not exist"):
        load_recording(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecordingError, match="recording.toml is missing"):
        load_recording(tmp_path / "empty")


def test_streams_not_overlapping(tmp_path):
    root = make_bundle(tmp_path / "b")
    rows = np.column_stack([np.arange(5.0, 6.0, 0.01), np.zeros((100, 18))])
    write_csv(root / "glove.csv", ["t", *GLOVE18_COLUMNS], rows)
    with pytest.raises(RecordingError, match="do not overlap in time"):
        load_recording(root)


def test_load_scene_reads_the_scene_without_the_hand_streams(tmp_path):
    from grasptrace.io import load_scene

    root = make_bundle(tmp_path / "b")
    rec = load_recording(root)
    (root / "glove.csv").write_text("not,a,glove\n")  # never parsed by load_scene
    (root / "tracker.csv").unlink()
    scene = load_scene(root)
    assert [r.role for r in scene.range_images] == [r.role for r in rec.range_images]
    np.testing.assert_array_equal(scene.range_image("before").points_W,
                                  rec.range_image("before").points_W)  # fmt: skip
    assert scene.range_image("nowhere") is None
    assert [o.name for o in scene.objects] == ["box"]
    np.testing.assert_array_equal(scene.objects[0].mesh.vertices, rec.objects[0].mesh.vertices)
    with pytest.raises(RecordingError):
        load_recording(root)
    (root / "recording.toml").write_text(TOML.replace("grasptrace-recording/1", "other/2"))
    with pytest.raises(RecordingError, match="format"):
        load_scene(root)
