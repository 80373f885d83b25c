"""Tests of the importers: Qualisys TSV, BVH and keypoint arrays; round trips; malformed input."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from grasptrace.cli import main
from grasptrace.hand import KEYPOINT_INDEX, HandModel, glove_to_keypoints_H
from grasptrace.importers import (
    export_bvh,
    export_keypoint_array,
    import_bvh,
    import_keypoint_array,
    import_qualisys,
    load_marker_map,
)
from grasptrace.importers.arrays import OPENXR_TO_MEDIAPIPE
from grasptrace.importers.qualisys import hand_keypoints_from_markers, read_qualisys_tsv
from grasptrace.io import load_recording
from grasptrace.transforms import apply_transform, invert_transform, make_transform, rot_x, rot_z

RATE = 50.0


def _moving_hand(n: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints (n, 21, 3) of the hand model under random glove angles and a moving T_W_H."""
    rng = np.random.default_rng(seed)
    glove = np.deg2rad(rng.uniform(0.0, 50.0, (n, 22)))
    kp_H = glove_to_keypoints_H(glove, HandModel())
    t = np.arange(n) / RATE
    T_W_Hs = make_transform(
        rot_z(1.5 * t) @ rot_x(0.7 * t), np.c_[0.3 + 0.2 * t, 0.1 * np.sin(3 * t), 0.1 + t * 0.05]
    )
    return t, apply_transform(T_W_Hs, kp_H)


def _bundle_keypoints(bundle) -> np.ndarray:
    """The keypoints as written to the bundle's keypoints.csv (empty fields NaN), checked to
    load as a valid recording."""
    load_recording(bundle)
    table = np.genfromtxt(bundle / "keypoints.csv", delimiter=",", skip_header=1)
    return table[:, 1:].reshape(len(table), 21, 3)


def _stderr_one_message(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and err.count("\n") == 0, err
    assert err.startswith("grasptrace import:"), err
    return err


# ------------------------------------------------------------------------- round trips


@pytest.mark.parametrize(("units", "up"), [("cm", "y"), ("m", "z"), ("mm", "y"), ("dm", "z")])
def test_bvh_round_trip(tmp_path, units, up):
    t, kp = _moving_hand()
    err = export_bvh(kp, t, tmp_path / "hand.bvh", units=units, up=up)
    assert err < 1e-12  # the model's bones are rigid
    res = import_bvh(tmp_path / "hand.bvh", tmp_path / "b", units=units, up=up)
    back = _bundle_keypoints(res.bundle)
    assert back.shape == kp.shape
    np.testing.assert_allclose(back, kp, atol=1e-6, rtol=0)
    assert np.max(np.abs(back - kp)) < 1e-9


def test_bvh_wrong_units_scale(tmp_path):
    t, kp = _moving_hand()
    export_bvh(kp, t, tmp_path / "hand.bvh", units="cm", up="y")
    res = import_bvh(tmp_path / "hand.bvh", tmp_path / "b", units="mm", up="y")
    np.testing.assert_allclose(_bundle_keypoints(res.bundle), kp / 10.0, atol=1e-9)


def test_bvh_zero_length_end_site_adds_tip_by_proportion(tmp_path):
    t, kp = _moving_hand()
    export_bvh(kp, t, tmp_path / "hand.bvh", units="cm", up="y")
    lines = (tmp_path / "hand.bvh").read_text().splitlines()
    # zero the End Site of the index finger (second digit)
    sites = [i for i, ln in enumerate(lines) if ln.strip() == "End Site"]
    k = sites[1] + 2
    indent = lines[k][: len(lines[k]) - len(lines[k].lstrip())]
    lines[k] = indent + "OFFSET 0.0 0.0 0.0"
    (tmp_path / "zero.bvh").write_text("\n".join(lines) + "\n")
    res = import_bvh(tmp_path / "zero.bvh", tmp_path / "b", units="cm", up="y")
    assert any("index_tip: added by the hand-model proportions" in w for w in res.warnings)
    back = _bundle_keypoints(res.bundle)
    i_pip, i_dip, i_tip = (KEYPOINT_INDEX[k] for k in ("index_pip", "index_dip", "index_tip"))
    mid = np.linalg.norm(back[:, i_dip] - back[:, i_pip], axis=1)
    dist = np.linalg.norm(back[:, i_tip] - back[:, i_dip], axis=1)
    np.testing.assert_allclose(dist / mid, 0.097 / 0.143, rtol=1e-9)
    # the other tips are untouched
    np.testing.assert_allclose(back[:, KEYPOINT_INDEX["middle_tip"]], kp[:, 12], atol=1e-9)


@pytest.mark.parametrize("suffix", [".npy", ".csv"])
@pytest.mark.parametrize("layout", ["mediapipe", "openxr"])
def test_array_round_trip(tmp_path, suffix, layout):
    t, kp = _moving_hand()
    kp[5, 3] = np.nan  # a missing keypoint stays missing
    path = export_keypoint_array(kp, tmp_path / f"kp{suffix}", t=t, layout=layout, units="cm",
                                 up="y")  # fmt: skip
    res = import_keypoint_array(path, tmp_path / "b", fps=RATE, layout=layout, units="cm", up="y")
    back = _bundle_keypoints(res.bundle)
    assert np.isnan(back[5, 3]).all()
    ok = np.isfinite(kp)
    np.testing.assert_allclose(back[ok], kp[ok], atol=1e-9, rtol=0)
    if suffix == ".npy" and layout == "openxr":
        raw = np.load(path, allow_pickle=False)
        assert raw.shape == (len(t), 26, 3)
        assert np.isnan(raw[:, 0]).all()  # the palm joint is not among the 21
        np.testing.assert_allclose(raw[:, OPENXR_TO_MEDIAPIPE[0]], kp[:, 0] @ _y_up().T * 100)


def _y_up():
    # world (z up) to file (y up): the inverse of (x, y, z) -> (x, -z, y)
    return np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


# ------------------------------------------------------------------------- Qualisys, synthetic


def _write_tsv(path, names, t, markers_mm, *, frames=None, truncate=False):
    n = len(t)
    head = [
        f"NO_OF_FRAMES\t{n if frames is None else frames}",
        "NO_OF_CAMERAS\t7",
        f"NO_OF_MARKERS\t{len(names)}",
        "FREQUENCY\t100",
        "DATA_INCLUDED\t3D",
        "MARKER_NAMES\t" + "\t".join(names),
        "Frame\tTime\t" + "\t".join(f"{nm} {a}" for nm in names for a in "XYZ") + "\t",
    ]
    rows = []
    for i in range(n):
        vals = ["" if np.isnan(v) else f"{v:.6f}" for v in markers_mm[i].ravel()]
        rows.append(f"{i + 1}\t{t[i]:.5f}\t" + "\t".join(vals))
    text = "\n".join(head + rows) + "\n"
    if truncate:
        text = text[: len(text) - 25]
    path.write_text(text)
    return path


def _synthetic_markers(mmap, n=30):
    """Marker tracks (mm) of a straight hand under a moving H, with the triad from the map."""
    model = mmap.model
    t = np.arange(n) / 100.0
    T_W_Hs = make_transform(rot_z(0.5 * t), np.c_[0.2 + 0.1 * t, 0.1 + 0 * t, 0.3 + 0 * t])
    T_H_M = invert_transform(mmap.T_triad_hand)
    # an equilateral-ish triad in its own frame, satisfying the triad frame definition
    tri_M = np.array([[0.03, 0.0, 0.0], [-0.015, 0.015, 0.0], [-0.015, -0.015, 0.0]])
    tri_H = apply_transform(T_H_M, tri_M)
    straight = glove_to_keypoints_H(np.zeros(22), model)
    lift = mmap.marker_radius + model.capsule_radii[5]  # index distal radius
    tip_H = straight[KEYPOINT_INDEX["index_tip"]] + [0, 0, lift]
    pip_H = straight[KEYPOINT_INDEX["index_pip"]] + [0, 0, mmap.marker_radius + 0.0095]
    pts_H = np.vstack([tri_H, tip_H, pip_H])
    pts_W = apply_transform(T_W_Hs, np.broadcast_to(pts_H, (n, 5, 3)))
    return t, T_W_Hs, pts_W * 1000.0, straight


def _index_map(tmp_path):
    text = """
name = "synthetic"
side = "right"
units = "mm"
marker_radius = 0.006
[hand]
triad = ["ht", "hl", "hr"]
T_triad_hand = [[1,0,0,-0.03],[0,1,0,0],[0,0,1,-0.02],[0,0,0,1]]
[keypoints]
index_tip = "it"
index_pip = "im"
"""
    p = tmp_path / "map.toml"
    p.write_text(text)
    return p


def test_qualisys_synthetic_geometry(tmp_path):
    mmap = load_marker_map(_index_map(tmp_path))
    t, T_W_Hs, mk, straight = _synthetic_markers(mmap)
    mk[7:9, 3] = np.nan  # the tip marker is lost for two samples
    names = ["ht", "hl", "hr", "it", "im"]
    tsv = _write_tsv(tmp_path / "x.tsv", names, t, mk)
    data = read_qualisys_tsv(tsv)
    np.testing.assert_allclose(data.marker("ht"), mk[:, 0] / 1000, atol=1e-9)
    T, valid, kp = hand_keypoints_from_markers(data, mmap)
    assert valid.all()
    np.testing.assert_allclose(T, T_W_Hs, atol=1e-8)
    want = apply_transform(T_W_Hs, np.broadcast_to(straight, (len(t), 21, 3)))
    for name in ("wrist", "index_mcp", "middle_mcp", "little_mcp", "thumb_cmc", "index_pip"):
        np.testing.assert_allclose(kp[:, KEYPOINT_INDEX[name]], want[:, KEYPOINT_INDEX[name]],
                                   atol=1e-8, err_msg=name)  # fmt: skip
    tip = KEYPOINT_INDEX["index_tip"]
    ok = np.isfinite(kp[:, tip, 0])
    assert list(np.flatnonzero(~ok)) == [7, 8]
    np.testing.assert_allclose(kp[ok, tip], want[ok, tip], atol=1e-8)
    assert np.isnan(kp[:, KEYPOINT_INDEX["index_dip"]]).all()  # never invented
    res = import_qualisys(tsv, tmp_path / "b", marker_map=mmap)
    toml = (res.bundle / "recording.toml").read_text()
    assert hashlib.sha256(tsv.read_bytes()).hexdigest() in toml
    assert 'file = "x.tsv"' in toml and "derived_keypoints" in toml
    rec = load_recording(res.bundle)
    assert rec.keypoints_W.shape[0] == len(t)


# ------------------------------------------------------------------------- real data


def test_qualisys_pillow_real_data(data_dir, tmp_path):
    from grasptrace.pipeline import analyze_to_folder

    folder = data_dir / "qualisys-hand-pillow"
    tsv = folder / "recording.tsv"
    before = hashlib.sha256(tsv.read_bytes()).hexdigest()
    assert main(["import", "qualisys", str(tsv), "-o", str(tmp_path / "b"), "-q"]) == 0
    assert hashlib.sha256(tsv.read_bytes()).hexdigest() == before
    rec = load_recording(tmp_path / "b")
    assert rec.n == 6000 and abs(rec.rate_hz - 100.0) < 1e-6
    assert rec.meta["source"]["sha256"] == before
    assert rec.meta["source"]["derived_keypoints"][0] == "wrist"
    assert rec.objects[0].name == "pillow" and rec.objects[0].track_t.size == 6000
    # the thumb tip marker has gaps longer than 0.25 s: reported by the reader
    assert any("keypoints:thumb_tip" in g.stream for g in rec.gaps)
    # fingertip keypoints lie marker radius + distal radius below the tip markers
    data = read_qualisys_tsv(tsv)
    d = np.linalg.norm(rec.keypoints_W[:, 8] - data.marker("index_tip"), axis=1)
    np.testing.assert_allclose(d[np.isfinite(d)], 0.006 + 0.0075, atol=1e-9)
    res = analyze_to_folder(tmp_path / "b", tmp_path / "out", quiet=True)
    assert (tmp_path / "out" / "task.json").is_file()
    prof = res.analysis.profiles
    assert prof.speed is not None and np.isfinite(prof.area).all()
    # the demonstrator closes the hand on the pillow 21 times: 21 dips of the tip polygon area
    # (prominence 16 to 60 cm^2, at least 2.5 s apart)
    from scipy.signal import find_peaks

    dips, props = find_peaks(-prof.area, prominence=8e-4, distance=150)
    assert len(dips) == 21
    assert np.all(np.diff(prof.t[dips]) > 2.0)
    assert 0.25 < float(np.max(prof.speed)) < 0.6


def test_mediapipe_wrist_local_real_data(data_dir, tmp_path):
    from grasptrace.pipeline import analyze_to_folder

    src = data_dir / "mediapipe-hand-keypoints" / "keypoints.npy"
    argv = ["import", "keypoints", str(src), "-o", str(tmp_path / "b"), "--fps", "30",
            "--wrist-local", "-q"]  # fmt: skip
    assert main(argv) == 0
    rec = load_recording(tmp_path / "b")
    assert rec.meta["keypoints"]["frame"] == "wrist"
    assert rec.n == 621 and abs(rec.rate_hz - 30.0) < 1e-6
    res = analyze_to_folder(tmp_path / "b", tmp_path / "out", quiet=True)
    prof = res.analysis.profiles
    assert prof.speed is None
    assert np.isfinite(prof.area).all() and 1e-4 < float(np.median(prof.area)) < 2e-2
    assert any("wrist-local" in w for w in res.analysis.warnings)


# ------------------------------------------------------------------------- malformed input


def test_malformed_tsv(tmp_path, capsys):
    mmap_path = _index_map(tmp_path)
    mmap = load_marker_map(mmap_path)
    t, _, mk, _ = _synthetic_markers(mmap)
    names = ["ht", "hl", "hr", "it", "im"]
    out = str(tmp_path / "b")
    cases = {
        "truncated": (_write_tsv(tmp_path / "a.tsv", names, t, mk, truncate=True), "truncated"),
        "frames": (_write_tsv(tmp_path / "b.tsv", names, t, mk, frames=99), "NO_OF_FRAMES"),
        "names": (_write_tsv(tmp_path / "c.tsv", ["ht", "hl", "xx", "it", "im"], t, mk), "hr"),
    }
    for what, (path, needle) in cases.items():
        assert main(["import", "qualisys", str(path), "-o", out, "--map", str(mmap_path)]) == 2
        err = _stderr_one_message(capsys)
        assert needle in err, (what, err)
    bad = tmp_path / "d.tsv"
    bad.write_text((tmp_path / "b.tsv").read_text().replace("NO_OF_FRAMES\t99", "NO_OF_FRAMES\t30")
                   .replace("\t0.01000\t", "\t0.01000\tabc", 1))  # fmt: skip
    assert main(["import", "qualisys", str(bad), "-o", out, "--map", str(mmap_path)]) == 2
    assert "line" in _stderr_one_message(capsys)
    assert not (tmp_path / "b").exists()


def test_malformed_bvh(tmp_path, capsys):
    t, kp = _moving_hand(n=5)
    export_bvh(kp, t, tmp_path / "h.bvh")
    text = (tmp_path / "h.bvh").read_text()
    out = str(tmp_path / "b")
    cut_hier = tmp_path / "cut1.bvh"
    cut_hier.write_text(text[: text.index("JOINT INDEX_PIP")] + "\nMOTION\n")
    cut_motion = tmp_path / "cut2.bvh"
    cut_motion.write_text("\n".join(text.splitlines()[:-2]) + "\n")
    bad_chan = tmp_path / "chan.bvh"
    bad_chan.write_text(
        text.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrot", 1)
    )
    no_wrist = tmp_path / "names.bvh"
    no_wrist.write_text(text.replace("ROOT WRIST", "ROOT Hips"))
    for path, needle in ((cut_hier, "truncated"), (cut_motion, "truncated"),
                         (bad_chan, "unknown channel"), (no_wrist, "wrist")):  # fmt: skip
        assert main(["import", "bvh", str(path), "-o", out]) == 2
        err = _stderr_one_message(capsys)
        assert needle in err, err


def test_malformed_arrays(tmp_path, capsys):
    _, kp = _moving_hand(n=6)
    out = str(tmp_path / "b")
    cases = []
    p = tmp_path / "shape.npy"
    np.save(p, kp[:, :20])
    cases.append((p, "shape"))
    p = tmp_path / "pickle.npy"
    np.save(p, np.array([kp[0], "x"], dtype=object), allow_pickle=True)
    cases.append((p, "pickled"))
    p = tmp_path / "nan.npy"
    np.save(p, np.full_like(kp, np.nan))
    cases.append((p, "NaN blocks"))
    p = tmp_path / "partial.npy"
    part = kp.copy()
    part[2, 4, 1] = np.nan
    np.save(p, part)
    cases.append((p, "only some of x, y, z"))
    p = tmp_path / "short.csv"
    export_keypoint_array(kp, p)
    p.write_text(p.read_text()[:-40] + "\n")
    cases.append((p, "line"))
    for path, needle in cases:
        assert main(["import", "keypoints", str(path), "-o", out, "--fps", "30"]) == 2
        err = _stderr_one_message(capsys)
        assert needle in err, err
    good = tmp_path / "good.npy"
    np.save(good, kp)
    assert main(["import", "keypoints", str(good), "-o", out]) == 2  # no --fps
    assert "--fps" in _stderr_one_message(capsys)
    assert not (tmp_path / "b").exists()
