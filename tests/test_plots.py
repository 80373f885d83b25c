"""Static figures (matplotlib, Agg) and the report's mesh helpers, on analysed output."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from PIL import Image
from test_report import analyzed_output

from grasptrace.repetition import RepetitionConfig, detect_repetition
from grasptrace.report import plots
from grasptrace.report.data import Spectrogram, capsule_mesh, decimate_mesh, load_report_data


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return load_report_data(analyzed_output(tmp_path_factory))


def _by_gid(ax, gid):
    return [a for a in ax.get_children() if a.get_gid() == gid]


def test_profiles_figure(data):
    subtasks = data.task["subtasks"]
    fig = plots.plot_profiles(data.t, data.area, data.speed, data.sweep_rate, subtasks)
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == [
        "fingertip area (cm²)",
        "hand speed (cm/s)",
        "sweep rate (cm³/s)",
    ]
    assert axes[-1].get_xlabel() == "time (s)"
    # The plotted values are the profiles in cm², cm/s and cm³/s.
    for ax, y, scale in zip(
        axes, (data.area, data.speed, data.sweep_rate), (1e4, 1e2, 1e6), strict=True
    ):
        (line,) = _by_gid(ax, "profile")
        np.testing.assert_allclose(line.get_ydata(), y * scale)
        np.testing.assert_allclose(line.get_xdata(), data.t)
    # One dashed line per breakpoint, at the breakpoint's time, on every axes.
    grasps = sorted(st["grasp_time"] for st in subtasks)
    releases = sorted(st["release_time"] for st in subtasks if st["release_time"] is not None)
    for ax in axes:
        g = sorted(ln.get_xdata()[0] for ln in _by_gid(ax, "breakpoint-grasp_time"))
        r = sorted(ln.get_xdata()[0] for ln in _by_gid(ax, "breakpoint-release_time"))
        np.testing.assert_allclose(g, grasps)
        np.testing.assert_allclose(r, releases)
    assert len(grasps) >= 1


def test_profiles_without_speed(data):
    fig = plots.plot_profiles(data.t, data.area, None, None, [])
    assert not _by_gid(fig.axes[1], "profile")
    assert "not available" in fig.axes[1].texts[0].get_text()


def _sine_spectrogram(freq=0.7):
    t = np.arange(0.0, 30.0, 0.05)
    area = 4e-3 + np.where((t > 8) & (t < 22), 1e-3 * np.sin(2 * np.pi * freq * t), 0.0)
    cfg = RepetitionConfig(window_s=4.0)
    full = detect_repetition(t, area, [(t[0], t[-1])], cfg)
    rep = detect_repetition(t, area, [(5.0, 25.0)], cfg)
    intervals = tuple((iv.start, iv.end, iv.frequency_hz, iv.cycles) for iv in rep.intervals)
    return Spectrogram(
        full.times,
        full.freqs,
        full.magnitude,
        rep.peak_times,
        rep.peak_freqs,
        rep.peak_magnitudes,
        intervals,
        cfg.window_s,
    )


def test_spectrogram_figure():
    spec = _sine_spectrogram(0.7)
    assert len(spec.intervals) == 1
    fig = plots.plot_spectrogram(spec, [(5.0, 25.0)])
    top, oblique = fig.axes[0], next(ax for ax in fig.axes if ax.name == "3d")
    assert top.get_xlabel() == "time (s)" and top.get_ylabel() == "frequency (Hz)"
    assert oblique.get_zlabel() == "magnitude (cm²)"
    (peaks,) = _by_gid(top, "peaks")
    xy = peaks.get_offsets()
    assert len(xy) == spec.peak_times.size > 0
    assert np.all(np.abs(xy[:, 1] - 0.7) < 0.1)  # the peaks sit at the sinusoid's frequency
    (band,) = _by_gid(top, "repetitive")
    x0, x1 = band.get_x(), band.get_x() + band.get_width()
    assert (x0, x1) == pytest.approx(spec.intervals[0][:2])
    assert 7.0 < x0 < 10.0 and 20.0 < x1 < 23.0
    # The magnitude image is in cm²: its maximum is near the sinusoid's amplitude (10 cm²).
    mesh = next(c for c in top.collections if c.get_array() is not None)
    assert float(np.max(mesh.get_array())) == pytest.approx(10.0, rel=0.25)


def test_grasp_figure(data):
    g = data.grasps[0]
    fig = plots.plot_grasp(g)
    axes = fig.axes
    assert len(axes) == 2 and all(ax.name == "3d" for ax in axes)
    assert axes[0].get_title().startswith("measured")
    assert axes[1].get_title().startswith(f"re-oriented ({g.angle_deg:.1f}°)")
    (contacts,) = _by_gid(axes[1], "contacts")
    assert len(contacts._offsets3d[0]) == len(g.contact_positions_W) > 0
    assert not _by_gid(axes[0], "contacts")  # found on the re-oriented hand only
    (poly,) = [c for c in axes[1].collections if isinstance(c, Poly3DCollection)]
    n_capsules = int(g.hand_after.valid[0, 1:].sum())
    palm = 2 if g.hand_after.valid[0, 0] else 0
    # object faces + capsule triangles (10 around, 2 cap rings: 5 bands x 20) + palm
    assert len(poly.get_facecolor()) == len(g.object_faces) + n_capsules * 100 + palm


def test_object_figure(data):
    o = data.objects[0]
    fig = plots.plot_object(o)
    tops = [ax for ax in fig.axes if ax.name != "3d"]
    assert len(tops) == 2 and len([ax for ax in fig.axes if ax.name == "3d"]) == 2
    (before,) = _by_gid(tops[0], "model-before")
    np.testing.assert_allclose(before.get_offsets(), o.model_before_W[:, :2])
    (pred,) = _by_gid(tops[1], "model-predicted")
    np.testing.assert_allclose(pred.get_offsets(), o.model_predicted_W[:, :2])
    if o.model_after_W is not None:
        (ref,) = _by_gid(tops[1], "model-refined")
        np.testing.assert_allclose(ref.get_offsets(), o.model_after_W[:, :2])
    (rng,) = _by_gid(tops[0], "range")
    assert len(rng.get_offsets()) == len(o.range_before_W)


def test_save_png_writes_a_palette_image(data, tmp_path):
    fig = plots.plot_profiles(data.t, data.area, data.speed, data.sweep_rate, [])
    path = plots.save_png(fig, tmp_path / "p.png", dpi=50)
    im = Image.open(path)
    assert im.mode == "P" and im.size == (400, 280)  # 8 x 5.6 inches at 50 dpi
    assert len(np.unique(np.asarray(im))) > 10


def test_capsule_mesh_lies_on_the_capsules():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(5, 3))
    b = a + rng.normal(size=(5, 3)) * 0.05
    r = rng.uniform(0.005, 0.02, 5)
    a[2] = np.nan  # skipped
    v, f = capsule_mesh(a, b, r, n_around=8, n_cap=3)
    assert v.shape == (4 * 8 * 8, 3) and f.shape == (4 * 7 * 8 * 2, 3)
    keep = np.array([0, 1, 3, 4])
    owner = keep[np.repeat(np.arange(4), 64)]
    # Distance of each vertex from its bone segment equals the radius.
    ab = b[owner] - a[owner]
    s = np.clip(np.einsum("ij,ij->i", v - a[owner], ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    d = np.linalg.norm(v - (a[owner] + s[:, None] * ab), axis=1)
    np.testing.assert_allclose(d, r[owner], rtol=1e-9)
    assert f.max() == len(v) - 1 and f.min() == 0


def test_decimate_mesh():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    assert len(mesh.faces) == 5120
    v, f = decimate_mesh(mesh.vertices, mesh.faces, 600)
    assert 100 < len(f) <= 600
    assert f.max() < len(v)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 0.05, atol=0.005)
    v2, f2 = decimate_mesh(mesh.vertices, mesh.faces, 10_000)
    assert v2 is not None and len(f2) == 5120
