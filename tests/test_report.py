"""The HTML report: from an analysed simulated recording, from a folder alone, the index."""

from __future__ import annotations

import json
import pathlib
import re
import sys

import numpy as np
import pytest

from grasptrace.cli import main
from grasptrace.report import (
    ASSETS_DIR,
    REPORT_INPUTS,
    ReportError,
    load_report_data,
    read_profiles,
    write_index,
    write_report,
)

SIM_SEED = 3


def analyzed_output(tmp_path_factory) -> pathlib.Path:
    """A simulated paper-cylinder recording analysed into a folder (made once per session).

    Returns the output folder; its recording is ``<folder>.rec`` beside it. Callers must not
    modify the folder: they copy it first.
    """
    from grasptrace.pipeline import analyze_to_folder
    from grasptrace.simulate import simulate

    base = tmp_path_factory.getbasetemp() / "report-fixture"
    out = base / "cyl-out"
    if not (out / "task.json").is_file():
        base.mkdir(exist_ok=True)
        rec = simulate("paper-cylinder", base / "cyl", seed=SIM_SEED, overwrite=True)
        analyze_to_folder(rec, out, quiet=True, force=True)
    return out


def copy_output(src: pathlib.Path, dst: pathlib.Path) -> pathlib.Path:
    """A copy of an output folder without its report (the recording path stays absolute)."""
    import shutil

    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("report.html", ASSETS_DIR))
    return dst


def sinusoid_folder(root: pathlib.Path, *, freq=0.8, rate=20.0, duration=30.0) -> pathlib.Path:
    """A hand-written results folder: one subtask whose manipulation phase (6–24 s) holds a
    sinusoidal fingertip area at ``freq`` Hz; the recording it names does not exist."""
    root.mkdir(parents=True)
    t = np.arange(0.0, duration, 1.0 / rate)
    area = 4e-3 + np.where((t >= 6.0) & (t <= 24.0), 1e-3 * np.sin(2 * np.pi * freq * t), 0.0)
    speed = 0.05 + 0.01 * np.cos(t)
    sweep = 1e-4 * np.ones_like(t)
    phase = np.where(t < 6.0, "pregrasp", np.where(t <= 24.0, "manipulation", "depart"))
    lines = ["t,area_m2,speed_m_s,sweep_rate_m3_s,phase"] + [
        f"{a:.6f},{b:.9g},{c:.9g},{d:.9g},{e}"
        for a, b, c, d, e in zip(t, area, speed, sweep, phase, strict=True)
    ]
    (root / "profiles.csv").write_text("\n".join(lines) + "\n")
    task = {
        "format": "grasptrace-task/1",
        "recording": str(root.parent / "no-such-recording"),
        "description": "hand-written fixture <with markup>",
        "hand": "right",
        "timeline": {"rate_hz": rate, "start": 0.0, "end": float(t[-1]), "frames": t.size},
        "subtasks": [
            {
                "index": 0,
                "phases": {
                    "pregrasp": [0.0, 6.0],
                    "manipulation": [6.0, 24.0],
                    "depart": [24.0, float(t[-1])],
                },
                "grasp_time": 6.0,
                "release_time": 24.0,
                "grasp_frame_time": 6.0,
                "object": None,
                "grasp": {"id": "none", "class": None, "name": "no grasp", "contacts": []},
                "motion": None,
                "repetitive": [],
            }
        ],
        "warnings": ["a warning with <b>markup</b>"],
        "parameters": {"repetition": {"window_s": 4.0}},
        "provenance": {"grasptrace_version": "0.1.0", "files": []},
    }
    (root / "task.json").write_text(json.dumps(task))
    return root


@pytest.fixture(scope="module")
def cyl(tmp_path_factory) -> pathlib.Path:
    return analyzed_output(tmp_path_factory)


def _snapshot(folder: pathlib.Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*")}


def test_report_from_the_folder_alone(cyl, tmp_path):
    out = copy_output(cyl, tmp_path / "out")
    task = json.loads((out / "task.json").read_text())
    rec = pathlib.Path(task["recording"])
    before_rec, before_parent = _snapshot(rec), sorted(tmp_path.iterdir())
    path = write_report(out, quiet=True)
    assert path == out / "report.html"
    # Only the output folder was written: the recording and the folder's parent are untouched.
    assert _snapshot(rec) == before_rec
    assert sorted(tmp_path.iterdir()) == before_parent
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left
    page = path.read_text()
    files = {p.name for p in (out / ASSETS_DIR).iterdir()}
    n = len(task["subtasks"])
    grasped = [st["index"] for st in task["subtasks"] if st["grasp"]["id"] != "none"]
    assert {"profiles.png", "plotly.min.js"} <= files
    assert {f"grasp_{i}.png" for i in grasped} <= files
    assert {f"object_{i}.png" for i in range(n)} <= files
    # Every image and script the page references exists in the folder.
    refs = re.findall(r"""(?:src|href)=['"]([^'"#]+)['"]""", page)
    assert refs
    for ref in refs:
        assert (out / ref).is_file(), ref
    assert page.count("plotly.min.js") == 1
    for i in grasped:
        assert f'id="view-grasp-{i}"' in page
    assert "volar.cylindrical.type2" in page
    assert "Taxonomy decision path" in page and "Virtual fingers" in page
    # The recording is 7.8 s: shorter than the spectrogram window, and the report says so.
    assert "shorter than the 9.5 s spectrogram window" in page
    # Provenance: every input file's hash and the parameters.
    for f in task["provenance"]["files"]:
        assert f["sha256"] in page
    assert "[registration]" in page
    size = sum(p.stat().st_size for p in out.rglob("*") if p.name != "task.json")
    assert size < 6e6


def test_report_from_the_analysis_matches_the_folder_alone(cyl, tmp_path):
    from grasptrace.config import config_from_dict
    from grasptrace.io import load_recording
    from grasptrace.pipeline import analyze

    out = copy_output(cyl, tmp_path / "out")
    task = json.loads((out / "task.json").read_text())
    analysis = analyze(load_recording(task["recording"]), config_from_dict(task["parameters"]))
    a = load_report_data(out, analysis)
    b = load_report_data(out)
    assert [g.subtask for g in a.grasps] == [g.subtask for g in b.grasps]
    for ga, gb in zip(a.grasps, b.grasps, strict=True):
        assert ga.time == pytest.approx(gb.time)
        np.testing.assert_allclose(ga.hand_after.a, gb.hand_after.a, atol=1e-9)
        np.testing.assert_allclose(ga.object_vertices_W, gb.object_vertices_W, atol=1e-9)
    np.testing.assert_allclose(a.area, b.area, rtol=1e-8, atol=1e-12)
    write_report(out, analysis, quiet=True)
    assert (out / ASSETS_DIR / "profiles.png").is_file()
    # Without report_inputs.npz in the folder, the in-memory analysis gives the same scenes.
    (out / REPORT_INPUTS).unlink()
    c = load_report_data(out, analysis)
    assert [g.subtask for g in c.grasps] == [g.subtask for g in b.grasps]
    for gc, gb in zip(c.grasps, b.grasps, strict=True):
        assert gc.time == gb.time
        for name in ("a", "b", "palm", "pad", "lateral", "valid"):
            want = getattr(gb.hand_before, name)
            np.testing.assert_array_equal(getattr(gc.hand_before, name), want)
        np.testing.assert_array_equal(gc.hand_before.radius, gb.hand_before.radius)


def test_grasp_scene_geometry(cyl):
    data = load_report_data(cyl)
    task = data.task
    g = data.grasps[0]
    st = next(s for s in task["subtasks"] if s["index"] == g.subtask)
    T = np.array(st["grasp"]["reorientation"]["T_world_correction"])
    # The re-oriented hand is the measured hand moved by the Pass-2 correction.
    a0 = g.hand_before.a[0]
    np.testing.assert_allclose(g.hand_after.a[0], a0 @ T[:3, :3].T + T[:3, 3], atol=1e-12)
    # The grasp frame is the one nearest grasp_frame_time.
    assert g.time == pytest.approx(st["grasp_frame_time"], abs=0.51 / task["timeline"]["rate_hz"])
    # The contacts lie on the posed object's surface (within the mesh's facet error).
    assert len(g.contact_positions_W) == len(st["grasp"]["contacts"]) > 0
    np.testing.assert_allclose(np.linalg.norm(g.contact_normals_W, axis=1), 1.0, atol=1e-6)
    o = data.objects[0]
    T_before = np.array(st["object"]["T_world_object_before"])
    centre = o.model_before_W.mean(axis=0)
    assert np.linalg.norm(centre - T_before[:3, 3]) < 0.08
    # Range points are cropped around the object.
    d = np.linalg.norm(o.range_before_W - T_before[:3, 3], axis=1)
    assert d.max() < 0.3 and len(o.range_before_W) > 100


def test_the_robot_grasps_are_drawn_on_the_object(cyl):
    # analysis.md §8: each made robot grasp's pads and palm on the object before the task, and
    # the gripper's path along the object's trajectory, composed with T_object_gripper.
    from grasptrace.report.plots import plot_object
    from grasptrace.robot import gripper_box_corners
    from grasptrace.transforms import apply_transform, transform_from_pos_quat_wxyz

    data = load_report_data(cyl)
    st = data.task["subtasks"][0]
    made = [g for g in st["robot_grasps"] if g["made"]]
    o = data.objects[0]
    assert [g.gripper for g in o.grippers] == [g["gripper"] for g in made] != []
    T_before = np.array(st["object"]["T_world_object_before"])
    rows = np.loadtxt(cyl / st["motion"]["trajectory_file"], delimiter=",", skiprows=1)
    T_W_Os = transform_from_pos_quat_wxyz(rows[:, 1:4], rows[:, 4:8])
    for view, g in zip(o.grippers, made, strict=True):
        T_OG = np.array(g["T_object_gripper"])
        corners, labels = gripper_box_corners(g["gripper"], g["opening_m"], T_OG)
        np.testing.assert_allclose(view.boxes_W, apply_transform(T_before, corners), atol=1e-12)
        assert view.labels == labels and labels[-1] == "palm"
        np.testing.assert_allclose(view.path_W, (T_W_Os @ T_OG)[:, :3, 3], atol=1e-12)
        assert view.opening_m == g["opening_m"] and view.force_closure == g["force_closure"]
    html = (cyl / "report.html").read_text(encoding="utf-8")
    assert "Robot grasps (analysis.md §8)" in html and "parallel_jaw gripper" in html
    fig = plot_object(o)
    assert any(a.get_gid() == "gripper-parallel_jaw" for ax in fig.axes for a in ax.lines)


def test_report_without_recording_shows_the_spectrogram(tmp_path):
    out = sinusoid_folder(tmp_path / "sine")
    page = write_report(out, quiet=True).read_text()
    assert "was not found" in page  # the recording named in task.json
    assert (out / ASSETS_DIR / "spectrogram.png").is_file()
    assert not (out / ASSETS_DIR / "grasp_0.png").exists()
    data = load_report_data(out)
    spec = data.spectrogram
    assert spec is not None and spec.window_s == 4.0  # the parameters in task.json
    assert len(spec.intervals) == 1
    start, end, f, _ = spec.intervals[0]
    assert f == pytest.approx(0.8, abs=0.05)
    assert 5.0 < start < 9.0 and 21.0 < end < 25.0
    assert spec.peak_freqs.size and np.all(np.abs(spec.peak_freqs - 0.8) < 0.1)
    # Escaped text from task.json, never raw markup.
    assert "&lt;with markup&gt;" in page and "<b>markup</b>" not in page
    assert f'<td class="num">{f:.3f}</td>' in page  # the interval's frequency, in a table


def test_rebuilding_replaces_the_old_figures(tmp_path):
    out = sinusoid_folder(tmp_path / "sine")
    write_report(out, quiet=True)
    stale = out / ASSETS_DIR / "grasp_7.png"
    stale.write_bytes(b"old")
    write_report(out, quiet=True)
    assert not stale.exists()
    assert (out / ASSETS_DIR / "profiles.png").is_file()


def test_without_plotly_the_report_keeps_static_figures(cyl, tmp_path, monkeypatch):
    out = copy_output(cyl, tmp_path / "out")
    # A fresh import of scene3d, with plotly not importable.
    monkeypatch.delitem(sys.modules, "grasptrace.report.scene3d", raising=False)
    monkeypatch.setitem(sys.modules, "plotly", None)
    page = write_report(out, quiet=True).read_text()
    assert "plotly is not installed" in page
    assert not (out / ASSETS_DIR / "plotly.min.js").exists()
    assert "plotly.min.js" not in page
    assert '<img src="report_files/grasp_0.png"' in page


def test_quiet_when_not_a_terminal(tmp_path, capsys):
    out = sinusoid_folder(tmp_path / "sine")
    write_report(out)  # stderr is not a TTY under pytest
    assert capsys.readouterr().err == ""


def test_read_profiles_errors(tmp_path):
    p = tmp_path / "profiles.csv"
    p.write_text("t,area\n0,1\n")
    with pytest.raises(ReportError, match="line 1: expected the header"):
        read_profiles(p)
    p.write_text("t,area_m2,speed_m_s,sweep_rate_m3_s,phase\n0,1,,,a\n0.1,x,,,a\n")
    with pytest.raises(ReportError, match=r"line 3: 'area_m2': expected a number, found 'x'"):
        read_profiles(p)
    p.write_text("t,area_m2,speed_m_s,sweep_rate_m3_s,phase\n0,1,,,a\n0.1,1,,\n")
    with pytest.raises(ReportError, match="line 3: expected 5 fields, found 4"):
        read_profiles(p)
    p.write_text("t,area_m2,speed_m_s,sweep_rate_m3_s,phase\n0,1,,,a\n0.1,2,,,b\n")
    t, area, speed, sweep, phase = read_profiles(p)
    np.testing.assert_allclose(area, [1.0, 2.0])
    assert speed is None and sweep is None and list(phase) == ["a", "b"]


def test_cli_report_and_index(tmp_path, capsys):
    root = tmp_path / "results"
    a = sinusoid_folder(root / "a")
    b = sinusoid_folder(root / "group" / "b")
    (root / ".b.tmp-xyz").mkdir()
    (root / ".b.tmp-xyz" / "task.json").write_text("{}")  # a half-written output: skipped
    assert main(["report", "-q", str(a)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert (a / "report.html").is_file() and not (b / "report.html").exists()
    assert main(["report", "--index", str(root)]) == 0
    index = (root / "index.html").read_text()
    assert (b / "report.html").is_file()  # missing reports are made
    assert "href='a/report.html'" in index and "href='group/b/report.html'" in index
    assert "src='group/b/report_files/profiles.png'" in index
    assert ".b.tmp" not in index
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "not a folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 2
    assert "task.json: not found" in capsys.readouterr().err


def test_index_of_nothing_is_an_error(tmp_path):
    with pytest.raises(ReportError, match="no folder under it holds a task.json"):
        write_index(tmp_path)


def test_long_recording_display_spectrogram_is_decimated():
    """Over 30,000 frames the display spectrogram runs at a reduced rate, says so, and still
    shows the signal's frequency."""
    import numpy as np

    from grasptrace.report.data import DISPLAY_MAX_FRAMES, _spectrogram

    t = np.arange(0, 400, 0.01)  # 40,000 frames at 100 Hz
    assert t.size > DISPLAY_MAX_FRAMES
    area = 0.005 + 0.001 * np.sin(2 * np.pi * 0.8 * t)
    notes: list[str] = []
    spec = _spectrogram(t, area, {"subtasks": [], "parameters": {}}, None, notes)
    assert spec is not None and any("block means of 8 frames" in n for n in notes)
    assert spec.times.size < t.size / 4
    k = np.argmax(spec.magnitude[:, spec.magnitude.shape[1] // 2])
    assert abs(spec.freqs[k] - 0.8) < 0.05


def _no_reanalysis(monkeypatch):
    """Make the hand track and the repetition analysis raise if anything calls them."""
    import grasptrace.repetition
    import grasptrace.track

    def refuse(*args, **kwargs):
        raise AssertionError("the report re-ran the analysis")

    monkeypatch.setattr(grasptrace.track, "hand_track", refuse)
    monkeypatch.setattr(grasptrace.repetition, "detect_repetition", refuse)


def test_report_from_the_folder_reads_report_inputs_and_reruns_nothing(cyl, tmp_path, monkeypatch):
    out = copy_output(cyl, tmp_path / "out")
    task = json.loads((out / "task.json").read_text())
    with np.load(out / REPORT_INPUTS) as z:
        inputs = {k: z[k] for k in z.files}
    # One entry per subtask: its grasp frame's time and the hand there (one frame, 15 bones).
    assert inputs["subtask_index"].tolist() == [st["index"] for st in task["subtasks"]]
    np.testing.assert_allclose(
        inputs["grasp_frame_time"], [st["grasp_frame_time"] for st in task["subtasks"]], atol=1e-6
    )
    assert inputs["hand_a"].shape == (len(task["subtasks"]), 15, 3)
    assert np.isfinite(inputs["hand_a"]).all()
    _no_reanalysis(monkeypatch)
    data = load_report_data(out)
    assert data.grasps and data.objects
    g = data.grasps[0]
    j = inputs["subtask_index"].tolist().index(g.subtask)
    np.testing.assert_array_equal(g.hand_before.a[0], inputs["hand_a"][j])
    assert g.time == inputs["grasp_frame_time"][j]
    page = write_report(out, quiet=True).read_text()
    assert f'id="view-grasp-{g.subtask}"' in page
    assert REPORT_INPUTS not in page  # no note about it


def test_an_old_folder_without_report_inputs_still_gets_a_report(cyl, tmp_path, monkeypatch):
    out = copy_output(cyl, tmp_path / "out")
    (out / REPORT_INPUTS).unlink()
    import grasptrace.track

    def refuse(*args, **kwargs):
        raise AssertionError("the report re-ran the hand track")

    monkeypatch.setattr(grasptrace.track, "hand_track", refuse)
    page = write_report(out, quiet=True).read_text()
    assert f"{REPORT_INPUTS} was not found" in page and "no grasp views" in page
    assert "Traceback" not in page
    files = {p.name for p in (out / ASSETS_DIR).iterdir()}
    assert "profiles.png" in files and not [f for f in files if f.startswith("grasp_")]
    assert "object_0.png" in files  # the object views need only task.json and the recording


@pytest.mark.parametrize(
    "content",
    [b"not a zip file", None],
    ids=["corrupt", "wrong-format"],
)
def test_unusable_report_inputs_give_a_note(cyl, tmp_path, content):
    out = copy_output(cyl, tmp_path / "out")
    path = out / REPORT_INPUTS
    if content is None:
        np.savez(path, format=np.array("something-else/9"), notes=np.array([], dtype=str))
    else:
        path.write_bytes(content)
    data = load_report_data(out)
    assert not data.grasps and data.objects
    assert any(n.startswith(REPORT_INPUTS) and "no grasp views" in n for n in data.notes)


def _fail_import(monkeypatch, name):
    """Make importing the report's scene3d fail as if ``name`` could not be imported."""
    import grasptrace.report.html as report_html

    def import_module(module, *args):
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)

    monkeypatch.setattr(report_html.importlib, "import_module", import_module)
    return report_html


@pytest.mark.parametrize("name", ["plotly", "plotly.graph_objects"])
def test_a_missing_plotly_means_no_interactive_views(monkeypatch, name):
    assert _fail_import(monkeypatch, name)._import_scene3d() is None


@pytest.mark.parametrize("name", ["narwhals", "grasptrace.report.data", "plotlyx"])
def test_a_broken_import_is_not_reported_as_plotly_missing(monkeypatch, tmp_path, name):
    report_html = _fail_import(monkeypatch, name)
    with pytest.raises(ModuleNotFoundError, match=name):
        report_html._import_scene3d()
    out = sinusoid_folder(tmp_path / "sine")  # a spectrogram view is tried
    with pytest.raises(ModuleNotFoundError, match=name):
        write_report(out, quiet=True)


def test_plots_and_scene3d_import_only_report_data():
    """No import cycle: the drawing modules take their types from report.data, never from the
    package or from html (which imports them)."""
    import ast

    root = pathlib.Path(__file__).resolve().parents[1] / "src" / "grasptrace" / "report"
    for name in ("plots.py", "scene3d.py", "data.py"):
        tree = ast.parse((root / name).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                "grasptrace.report"
            ):
                assert node.module == "grasptrace.report.data" and name != "data.py", (
                    name,
                    node.module,
                )
            if isinstance(node, ast.Import):
                assert not any(a.name.startswith("grasptrace.report") for a in node.names)


def test_importing_the_report_package_imports_no_plotting_library():
    import subprocess

    code = (
        "import sys, grasptrace.report; "
        "print(sorted(m for m in ('matplotlib', 'plotly', 'grasptrace.report.plots', "
        "'grasptrace.report.scene3d', 'grasptrace.track') if m in sys.modules))"
    )
    src = pathlib.Path(__file__).resolve().parents[1] / "src"
    res = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(src), "PATH": ""},
        check=True,
    )
    assert res.stdout.strip() == "[]"


def test_the_spectrogram_is_read_from_report_inputs(tmp_path, monkeypatch):
    """The display spectrogram, the peaks and the intervals come from report_inputs.npz, as
    the analysis found them (here a stand-in analysis of the sinusoid folder's profiles)."""
    from types import SimpleNamespace

    from grasptrace.repetition import RepetitionConfig, detect_repetition
    from grasptrace.report import write_report_inputs

    out = sinusoid_folder(tmp_path / "sine")
    t, area, *_ = read_profiles(out / "profiles.csv")
    cfg = RepetitionConfig(window_s=4.0)
    rep = detect_repetition(t, area, [(6.0, 24.0)], cfg)
    analysis = SimpleNamespace(
        profiles=SimpleNamespace(t=t, area=area),
        config=SimpleNamespace(repetition=cfg),
        repetition=rep,
        subtasks=(),
        track=SimpleNamespace(t=t),
    )
    write_report_inputs(analysis, out)
    _no_reanalysis(monkeypatch)
    spec = load_report_data(out).spectrogram
    assert spec is not None and spec.window_s == 4.0
    assert spec.intervals == tuple(
        (iv.start, iv.end, iv.frequency_hz, iv.cycles) for iv in rep.intervals
    )
    assert len(spec.intervals) == 1 and abs(spec.intervals[0][2] - 0.8) < 0.05
    np.testing.assert_array_equal(spec.peak_freqs, rep.peak_freqs)
    assert spec.magnitude.shape == (spec.freqs.size, spec.times.size) == (spec.freqs.size, t.size)
    page = write_report(out, quiet=True).read_text()
    assert (out / ASSETS_DIR / "spectrogram.png").is_file() and REPORT_INPUTS not in page


def test_read_profiles_fast_reader_matches_the_row_by_row_reader(tmp_path):
    from grasptrace.report.data import _profiles_by_row

    rng = np.random.default_rng(5)
    n = 500
    t = np.cumsum(rng.uniform(0.005, 0.02, n))
    cols = rng.normal(0.0, 1.0, (n, 3))
    phases = rng.choice(["pregrasp", "manipulation", "depart", ""], n)
    lines = ["t,area_m2,speed_m_s,sweep_rate_m3_s,phase"]
    for i in range(n):
        cells = [f"{t[i]:.6f}"] + [f"{v:.9g}" for v in cols[i]]
        if i % 7 == 0:
            cells[2] = ""  # a missing speed
        if i % 11 == 0:
            cells[3] = ""
        lines.append(",".join(cells + [str(phases[i])]))
        if i % 97 == 0:
            lines.append("")  # blank lines are skipped
    p = tmp_path / "profiles.csv"
    p.write_text("\n".join(lines) + "\n")
    got_t, got_area, got_speed, got_sweep, got_phase = read_profiles(p)
    values, phase = _profiles_by_row(p, p.read_text().splitlines())
    np.testing.assert_array_equal(got_t, values[:, 0])
    np.testing.assert_array_equal(got_area, values[:, 1])
    np.testing.assert_array_equal(got_speed, values[:, 2])
    np.testing.assert_array_equal(got_sweep, values[:, 3])
    assert got_phase.tolist() == phase.tolist() == phases.tolist()
    assert np.isnan(got_speed[::7]).all() and np.isfinite(got_speed[1::7]).all()
    # A blank (not empty) field is an error for both, named by its line.
    p.write_text("\n".join([lines[0], "0.1,1,1,1,a", "", "0.5, ,1,1,a", "0.6,1,1,1,a"]))
    with pytest.raises(ReportError, match="line 4: 'area_m2': expected a number, found ' '"):
        read_profiles(p)
